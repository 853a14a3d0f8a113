"""`python -m tools.checkpoint_edit`: edits in place, and a bad path is a one-line exit."""
import shutil
from pathlib import Path

import pytest

from perception import checkpoint as ckpt_io
from tools.checkpoint_edit import main

SHIPPED_MUG = Path(__file__).resolve().parents[2] / "assets" / "checkpoints" / "mug.pt"


def test_a_missing_checkpoint_is_a_one_line_exit(tmp_path):
    with pytest.raises(SystemExit, match=r"^checkpoint: .*missing\.pt"):
        main(["set-hypotheses", "3", str(tmp_path / "missing.pt")])


def test_set_hypotheses_is_written_to_the_file(tmp_path, capsys):
    path = tmp_path / "mug.pt"
    shutil.copy(SHIPPED_MUG, path)
    before = ckpt_io.load(path).config.hypotheses.num
    main(["set-hypotheses", str(before + 2), str(path)])
    assert f"hypotheses.num = {before + 2}" in capsys.readouterr().out
    assert ckpt_io.load(path).config.hypotheses.num == before + 2


def test_set_tracking_prior_dims_is_written_to_the_file(tmp_path, capsys):
    path = tmp_path / "mug.pt"
    shutil.copy(SHIPPED_MUG, path)
    main(["set-tracking-prior-dims", "pose", str(path)])
    assert "tracking_prior_dims = pose" in capsys.readouterr().out
    assert ckpt_io.load(path).config.tracking_prior_dims == "pose"
    with pytest.raises(SystemExit):  # not a choice: argparse's one-line usage error
        main(["set-tracking-prior-dims", "yaw", str(path)])
