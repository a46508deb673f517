"""safetime_env.outputs: results replace earlier files only whole, and failures leave no trace."""

from __future__ import annotations

import pytest

from safetime_env.outputs import StagedFiles, check_output_dir, replace_directory, write_text


def test_staged_files_move_in_together_on_success(tmp_path):
    (tmp_path / "a.txt").write_text("old a")
    with StagedFiles(tmp_path) as files:
        files.path("a.txt").write_text("new a")
        files.path("b.png").write_bytes(b"png")
        assert (tmp_path / "a.txt").read_text() == "old a"  # nothing moves before the end
    assert (tmp_path / "a.txt").read_text() == "new a" and (tmp_path / "b.png").read_bytes() == b"png"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.png"]


def test_staged_files_are_discarded_on_an_exception(tmp_path):
    (tmp_path / "a.txt").write_text("old a")
    with pytest.raises(RuntimeError):
        with StagedFiles(tmp_path) as files:
            files.path("a.txt").write_text("half")
            raise RuntimeError("the work failed")
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"] and (tmp_path / "a.txt").read_text() == "old a"


def test_staged_paths_keep_the_suffix_and_refuse_reuse_and_subpaths(tmp_path):
    with StagedFiles(tmp_path / "new") as files:
        assert files.path("plot.png").suffix == ".png"
        with pytest.raises(ValueError, match="already staged"):
            files.path("plot.png")
        with pytest.raises(ValueError, match="plain file name"):
            files.path("../escape.txt")
    assert (tmp_path / "new" / "plot.png").exists()


def test_write_text_and_replace_directory(tmp_path):
    write_text(tmp_path / "x.json", "{}")
    assert (tmp_path / "x.json").read_text() == "{}"
    old, new = tmp_path / "logs", tmp_path / "staged"
    old.mkdir()
    (old / "progress.csv").write_text("old")
    new.mkdir()
    (new / "progress.csv").write_text("new")
    replace_directory(new, old)
    assert (old / "progress.csv").read_text() == "new" and not new.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["logs", "x.json"]


def test_check_output_dir_names_the_argument_and_creates_nothing(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="--out .*existing file"):
        check_output_dir(tmp_path / "file", "--out")
    with pytest.raises(ValueError, match="out_dir .*is a file"):
        check_output_dir(tmp_path / "file" / "below", "out_dir")
    assert check_output_dir(tmp_path / "a" / "b") == tmp_path / "a" / "b" and not (tmp_path / "a").exists()
