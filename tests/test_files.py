"""Files written atomically get the permissions a plain write would give (not tempfile's 0o600)."""

import os
import stat

from tools.files import save_atomic, save_folder_atomic


def test_new_file_and_set_folder_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        save_atomic(tmp_path / "a.toml", "x = 1\n")
        assert stat.S_IMODE((tmp_path / "a.toml").stat().st_mode) == 0o644
        save_folder_atomic(tmp_path / "set", lambda d: (d / "meta.json").write_text("{}"))
        assert stat.S_IMODE((tmp_path / "set").stat().st_mode) == 0o755
    finally:
        os.umask(old)


def test_a_replaced_file_keeps_its_permissions(tmp_path):
    p = tmp_path / "b.toml"
    p.write_text("old\n")
    p.chmod(0o640)
    save_atomic(p, "new\n")
    assert p.read_text() == "new\n" and stat.S_IMODE(p.stat().st_mode) == 0o640
