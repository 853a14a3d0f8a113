"""Where episodes build their object instances."""
from grasping.scene import default_cache_dir


def test_episode_instances_go_to_the_user_cache_never_the_working_directory(monkeypatch, tmp_path):
    monkeypatch.delenv("FLOW6D_OBJECTS", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert default_cache_dir() == tmp_path / "xdg" / "flow6d" / "objects"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert default_cache_dir() == tmp_path / "home" / ".cache" / "flow6d" / "objects"
    monkeypatch.setenv("FLOW6D_OBJECTS", str(tmp_path / "mine"))
    assert default_cache_dir() == tmp_path / "mine"
