"""Fixed colours, so ground truth and estimates look the same in every recording."""
from __future__ import annotations

Rgb = tuple[int, int, int]

# Ground truth is green and estimates orange everywhere: a glance tells which box is which.
GT: Rgb = (40, 200, 90)
EST: Rgb = (255, 140, 0)
GT_JOINT: Rgb = (0, 170, 255)
EST_JOINT: Rgb = (230, 40, 200)
GRASP_CANDIDATE: Rgb = (160, 160, 160)
GRASP_CHOSEN: Rgb = (255, 215, 0)
GRASP_REJECTED: Rgb = (220, 40, 40)  # candidates left when planning failed
PLAN: Rgb = (255, 255, 255)
TABLE: Rgb = (150, 120, 90)
BACKGROUND: Rgb = (0, 0, 0)

# Frame triads: x red, y green, z blue, the convention of every 3D tool.
AXIS_XYZ: tuple[Rgb, Rgb, Rgb] = ((230, 50, 50), (50, 200, 50), (60, 90, 255))

# Part colours (a colour-blind-safe qualitative palette); part p uses PART_PALETTE[p % len].
PART_PALETTE: tuple[Rgb, ...] = (
    (0, 114, 178),
    (230, 159, 0),
    (0, 158, 115),
    (204, 121, 167),
    (86, 180, 233),
    (213, 94, 0),
    (240, 228, 66),
    (120, 120, 120),
)


def part_color(part: int) -> Rgb:
    """Colour of part index `part` (0 is the root part)."""
    return PART_PALETTE[int(part) % len(PART_PALETTE)]
