"""Names of the grasp features an instance carries (`Instance.features`), in one place.

Every feature is a list of points [x, y, z] in the canonical rest frame (metres) under its name,
and the part index of each point under the name + `PART_SUFFIX`: a point on a moving part (a
drawer handle) moves with that part, so the planner maps it through the part's pose.

Per category (part index in brackets):
- bottle: GRASP body middle [0]; TOP cap centre [0].
- can: GRASP body middle [0]; TOP lid centre [0].
- mug: HANDLE outermost point of the handle's centre line [0]; RIM rim point opposite the handle,
  on the wall's mid-line [0]; HANDLE_BOX_MIN / HANDLE_BOX_MAX corners of the handle's box [0].
- bowl: RIM four points on the rim's mid-line at +x, +y, -x, -y [0].
- box: GRASP box centre [0] (the narrow, graspable side is along y).
- laptop: HANDLE centre of the lid's front edge [1]; BASE_FRONT centre of the base's front edge [0].
- eyeglasses: GRASP centre of the bridge [0].
- scissors: GRASP middle of the closed blades [0]; HANDLE centres of the two finger rings [0, 1].
- dishwasher: HANDLE centre of the door handle's bar [1].
- drawer: HANDLE centre of each drawer's handle, top to bottom [1, 2, 3].
"""
from __future__ import annotations

GRASP = "grasp"
TOP = "top"
HANDLE = "handle"
RIM = "rim"
BASE_FRONT = "base_front"
HANDLE_BOX_MIN = "handle_box_min"
HANDLE_BOX_MAX = "handle_box_max"

PART_SUFFIX = "_parts"
