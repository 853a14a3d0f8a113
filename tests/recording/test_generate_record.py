"""`flow6d generate --record` writes a recording that rerun's own reader reads back."""
import subprocess
import sys

from recording import paths, read_recording


def test_generate_record_reads_back(tmp_path):
    rrd = tmp_path / "gen.rrd"
    result = subprocess.run(
        [sys.executable, "-m", "flow6d_cli.main", "generate", "--category", "drawer", "--num", "3",
         "--shard-size", "3", "--instances", "1", "--out", str(tmp_path / "d"), "--record", str(rrd)],
        capture_output=True, text=True, timeout=180,
    )
    assert result.returncode == 0, result.stderr
    summary = read_recording(rrd)
    for entity in (paths.CAMERA, paths.CAMERA_DEPTH, paths.CAMERA_SEGMENTATION, paths.POINTS,
                   paths.GT_BOXES, paths.GT_JOINTS):
        assert entity in summary.entities, f"{entity} missing from {sorted(summary.entities)}"
        assert summary.entities[entity].times(paths.SAMPLE) == [0, 1, 2]
    # a drawer has 4 parts and 3 prismatic joints in every sample
    assert summary.entities[paths.GT_BOXES].instances("Boxes3D:half_sizes") == [4, 4, 4]
    assert summary.entities[paths.GT_JOINTS].instances("Arrows3D:vectors") == [3, 3, 3]
