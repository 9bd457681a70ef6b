"""Where qpvfs writes (qpvfs.output) and what C code prints (qpvfs.c_output)."""

import ctypes
import os

import pytest

from qpvfs.c_output import captured_fd
from qpvfs.errors import DomainError
from qpvfs.output import LABEL_MAX_LENGTH, inside, is_label, out_folder, staged_folder, write_atomic

BAD_NAMES = ["/abs/x", "../x", "a/b", "a\\b", "a\0b", ".", "..", "", None, 3]


@pytest.mark.parametrize("name", ["x.npz", "report.md", ".x.npz.tmp", "a..b", "label with space"])
def test_inside_names_a_file_directly_in_the_folder(tmp_path, name):
    path = inside(tmp_path, name)
    assert path == tmp_path / name and path.resolve().parent == tmp_path.resolve()


@pytest.mark.parametrize("name", BAD_NAMES)
def test_inside_refuses_anything_but_one_file_name(tmp_path, name):
    with pytest.raises(DomainError, match=r"file name .* expected one file name \(no '/', '\\', NUL"):
        inside(tmp_path, name)


@pytest.mark.parametrize("label", ["classical", "dls_eta1e-6", "decrease.hqp.proxsuite", "a+b=c", "_",
                                   "x" * LABEL_MAX_LENGTH])
def test_labels_accepted(label):
    assert is_label(label)


@pytest.mark.parametrize("label", [*BAD_NAMES, ".hidden", "-rf", "a..b", "a b", "é", "x" * (LABEL_MAX_LENGTH + 1),
                                   "a:b", "a*b", "a\nb"])
def test_labels_refused(label):
    assert not is_label(label)


def test_out_folder_is_created_and_a_file_or_an_uncreatable_folder_refused(tmp_path):
    assert out_folder(tmp_path / "a" / "b") == tmp_path / "a" / "b" and (tmp_path / "a" / "b").is_dir()
    assert list((tmp_path / "a" / "b").iterdir()) == []  # the write probe leaves nothing
    (tmp_path / "f").write_text("keep")
    with pytest.raises(DomainError, match=r"^out '.*f': expected a folder; found a file$"):
        out_folder(tmp_path / "f")
    with pytest.raises(DomainError, match=r"^out '.*f/sub': cannot create or write to this folder \(Not a directory\)"):
        out_folder(tmp_path / "f" / "sub")
    assert (tmp_path / "f").read_text() == "keep"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes in a read-only folder")
def test_out_folder_refuses_a_read_only_folder(tmp_path):
    tmp_path.chmod(0o500)
    try:
        with pytest.raises(DomainError, match=r"cannot create or write to this folder \(Permission denied\)"):
            out_folder(tmp_path)
    finally:
        tmp_path.chmod(0o700)


def test_out_folder_refuses_a_folder_it_cannot_create_even_as_root():
    """/sys takes no new folder, not even from root (Linux)."""
    if not os.path.isdir("/sys/kernel"):
        pytest.skip("no /sys")
    with pytest.raises(DomainError, match=r"^out '/sys/qpvfs_out': cannot create or write to this folder"):
        out_folder("/sys/qpvfs_out")


def test_write_atomic_replaces_the_file_and_an_interrupted_write_leaves_the_old_one(tmp_path):
    path = tmp_path / "x.txt"
    write_atomic(path, "old")
    write_atomic(path, lambda file: file.write(b"new"))
    assert path.read_text() == "new"

    def interrupted(file):
        file.write(b"partial")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_atomic(path, interrupted)
    assert path.read_text() == "new" and sorted(p.name for p in tmp_path.iterdir()) == ["x.txt"]


def test_a_staged_folder_replaces_the_old_one_only_when_complete(tmp_path):
    final = tmp_path / "r"
    with staged_folder(final) as folder:
        (folder / "a").write_text("1")
    with pytest.raises(KeyboardInterrupt), staged_folder(final) as folder:
        (folder / "a").write_text("2")
        raise KeyboardInterrupt
    assert (final / "a").read_text() == "1" and sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_captured_fd_keeps_what_c_code_writes_off_the_descriptor(capfd):
    libc = ctypes.CDLL(None)
    with captured_fd(2) as err:
        os.write(2, b"from fd 2\n")
    with captured_fd(1) as out:
        libc.printf(b"from C printf\n")  # buffered by C stdio: flushed at the end of the block
    with pytest.raises(RuntimeError), captured_fd(2) as failing:
        os.write(2, b"before the error\n")
        raise RuntimeError
    assert (err.text, out.text, failing.text) == ("from fd 2\n", "from C printf\n", "before the error\n")
    assert capfd.readouterr() == ("", "")
    os.write(2, b"restored\n")
    assert capfd.readouterr().err == "restored\n"
