"""Output folders: nnpid replaces only folders it wrote (issue 7 §1; docs/reliability.md).

Every refusal runs on a temporary folder, and every pre-existing file is compared byte for byte
afterwards. Nothing here points at a real folder: `check_out_dir` on the root only reads it.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import stat
from pathlib import Path

import pytest
from conftest import fork_child, wait_child
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nnpid import outdir
from nnpid.cli import main
from nnpid.outdir import MARKER, OutputError, check_out_dir, staged

POINTS = "x,y\n0,0\n1,0.5\n2,0\n3,0.5\n"


def snapshot(root: Path) -> dict[str, bytes | None]:
    """Every path under `root` with its bytes (None for folders), symlinks not followed."""
    found: dict[str, bytes | None] = {}
    for path in sorted(root.rglob("*")):
        rel = path.relative_to(root).as_posix()
        if path.is_symlink():
            found[rel] = os.readlink(path).encode()
        elif path.is_dir():
            found[rel] = None
        else:
            found[rel] = path.read_bytes()
    return found


def home_like(root: Path) -> Path:
    """A folder that looks like a user's home: dotfiles, keys, a thesis, a repository."""
    (root / ".ssh").mkdir(parents=True)
    (root / ".ssh" / "id_ed25519").write_text("-----BEGIN OPENSSH PRIVATE KEY-----\n")
    (root / ".bashrc").write_text("export PATH=$HOME/bin:$PATH\n")
    (root / "thesis").mkdir()
    (root / "thesis" / "chapter1.tex").write_text("\\chapter{Introduction}\n")
    (root / "repo" / ".git").mkdir(parents=True)
    (root / "repo" / ".git" / "HEAD").write_text("ref: refs/heads/main\n")
    return root


def track(out: Path, tmp_path: Path, *extra: str) -> int:
    points = tmp_path / "p.csv"
    points.write_text(POINTS)
    return main(["track", "--points", str(points), "--controller", "kanayama",
                 "--out", str(out), "--quiet", *extra])  # fmt: skip


def fake_outputs(out: Path, overwrite: bool, text: str = "new") -> None:
    """What a command does to its output folder, without the simulation."""
    target = check_out_dir(out, overwrite)
    with staged(target, overwrite, "test") as tmp:
        (tmp / "metrics.json").write_text(text)
        (tmp / "figures").mkdir()
        (tmp / "figures" / "a.png").write_bytes(b"png")


@pytest.mark.parametrize("overwrite", [False, True])
def test_a_home_folder_is_refused_and_untouched(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], overwrite: bool
) -> None:
    home = home_like(tmp_path / "home")
    before = snapshot(tmp_path)
    assert track(home, tmp_path, *(["--overwrite"] if overwrite else [])) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1
    assert "was not written by nnpid" in err
    after = snapshot(tmp_path)
    after.pop("p.csv")
    before.pop("p.csv", None)
    assert after == before


@pytest.mark.parametrize(
    "make",
    [
        lambda d: (d / "notes.txt").write_text("mine"),  # a single user file
        lambda d: (d / ".hidden").write_text("mine"),  # hidden files count
        lambda d: (d / "empty_sub").mkdir(),  # an empty folder of the user's
        lambda d: (d / "link").symlink_to("/nonexistent"),  # a symlink of the user's
    ],
)
def test_any_non_empty_folder_without_marker_is_refused(tmp_path: Path, make) -> None:
    out = tmp_path / "out"
    out.mkdir()
    make(out)
    before = snapshot(tmp_path)
    with pytest.raises(ValueError, match="not written by nnpid"):
        check_out_dir(out, True)
    assert snapshot(tmp_path) == before


def test_an_nnpid_folder_is_replaced_only_with_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "out"
    fake_outputs(out, False, "first")
    assert (out / MARKER).is_file()
    marker = json.loads((out / MARKER).read_text())
    assert set(marker["files"]) == {"metrics.json", "figures/a.png"} and marker["command"] == "test"
    with pytest.raises(ValueError, match="pass --overwrite"):
        check_out_dir(out, False)
    fake_outputs(out, True, "second")
    assert (out / "metrics.json").read_text() == "second"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no stray staging folders


@pytest.mark.parametrize("change", ["add", "modify", "add_folder"])
def test_an_nnpid_folder_a_user_changed_is_refused(tmp_path: Path, change: str) -> None:
    out = tmp_path / "out"
    fake_outputs(out, False)
    if change == "add":
        (out / "figures" / "my_plot.svg").write_text("mine")
    elif change == "modify":
        (out / "metrics.json").write_text("edited by hand")
    else:
        (out / "extra").mkdir()
    before = snapshot(tmp_path)
    with pytest.raises(ValueError, match="did not write or that changed"):
        check_out_dir(out, True)
    assert snapshot(tmp_path) == before


def test_a_deleted_output_file_does_not_protect_the_folder(tmp_path: Path) -> None:
    out = tmp_path / "out"
    fake_outputs(out, False)
    (out / "metrics.json").unlink()
    assert check_out_dir(out, True) == out.resolve()


def test_a_corrupt_or_foreign_marker_protects_nothing(tmp_path: Path) -> None:
    out = tmp_path / "out"
    fake_outputs(out, False)
    (out / MARKER).write_text('{"marker_version": 99, "files": {}}')
    with pytest.raises(ValueError, match="did not write"):
        check_out_dir(out, True)
    (out / MARKER).write_text("{not json")
    with pytest.raises(ValueError, match="did not write"):
        check_out_dir(out, True)


def test_root_current_folder_parents_and_mount_points_are_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    with pytest.raises(ValueError):
        check_out_dir(Path("/"), True)  # only read: the check refuses before anything is done
    inner = tmp_path / "a" / "b"
    inner.mkdir(parents=True)
    monkeypatch.chdir(inner)
    for out in (Path("."), Path(".."), tmp_path):
        with pytest.raises(ValueError, match="current folder"):
            check_out_dir(out, True)
    monkeypatch.chdir(tmp_path)
    mount = tmp_path / "mnt"
    mount.mkdir()
    monkeypatch.setattr(outdir.os.path, "ismount", lambda p: Path(p) == mount)
    with pytest.raises(ValueError, match="mount point"):
        check_out_dir(mount, True)


def test_symlinks_are_resolved_or_refused(tmp_path: Path) -> None:
    dangling = tmp_path / "dangling"
    dangling.symlink_to(tmp_path / "missing")
    with pytest.raises(ValueError, match="does not exist"):
        check_out_dir(dangling, True)
    assert not (tmp_path / "missing").exists()
    home = home_like(tmp_path / "home")
    link = tmp_path / "link"
    link.symlink_to(home)
    before = snapshot(tmp_path)
    with pytest.raises(ValueError, match=r"-> .*home.*not written by nnpid"):
        check_out_dir(link, True)
    assert snapshot(tmp_path) == before
    real = tmp_path / "real"
    fake_outputs(real, False, "old")
    alias = tmp_path / "alias"
    alias.symlink_to(real)
    fake_outputs(alias, True, "new")  # the rule applied to the target, which is replaced
    assert alias.is_symlink() and (real / "metrics.json").read_text() == "new"


@pytest.mark.parametrize("mask", [0o022, 0o027, 0o077])
def test_created_folders_follow_the_umask(tmp_path: Path, mask: int) -> None:
    old = os.umask(mask)
    try:
        fake_outputs(tmp_path / "deep" / "out", False)
    finally:
        os.umask(old)
    for folder in (tmp_path / "deep", tmp_path / "deep" / "out"):
        assert stat.S_IMODE(folder.stat().st_mode) == 0o777 & ~mask, folder


def test_an_interrupt_leaves_the_old_folder_and_no_staging(tmp_path: Path) -> None:
    out = tmp_path / "out"
    fake_outputs(out, False, "old")
    before = snapshot(tmp_path)
    with pytest.raises(KeyboardInterrupt), staged(check_out_dir(out, True), True, "t") as tmp:
        (tmp / "metrics.json").write_text("half")
        raise KeyboardInterrupt
    assert snapshot(tmp_path) == before


def test_a_failing_exchange_keeps_the_old_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "out"
    fake_outputs(out, False, "old")
    before = snapshot(tmp_path)

    def broken(a: Path, b: Path) -> None:
        raise OSError(errno.EIO, "Input/output error")

    monkeypatch.setattr(outdir, "_exchange", broken)
    with pytest.raises(OutputError, match="Input/output error"):
        fake_outputs(out, True)
    assert snapshot(tmp_path) == before


def test_the_exchange_is_atomic_and_swaps_both_ways(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    (a / "f").write_text("a")
    (b / "f").write_text("b")
    outdir._exchange(a, b)
    assert (a / "f").read_text() == "b" and (b / "f").read_text() == "a"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b"]


def test_a_file_put_into_out_during_the_run_is_kept(tmp_path: Path) -> None:
    out = tmp_path / "out"
    target = check_out_dir(out, False)
    with pytest.raises(OutputError, match="changed during the run"):
        with staged(target, False, "t") as tmp:
            (tmp / "metrics.json").write_text("new")
            out.mkdir()
            (out / "mine.txt").write_text("written meanwhile")
    assert snapshot(tmp_path) == {"out": None, "out/mine.txt": b"written meanwhile"}


def test_a_file_put_into_an_nnpid_folder_during_an_overwrite_is_kept(tmp_path: Path) -> None:
    out = tmp_path / "out"
    fake_outputs(out, False, "old")
    with pytest.raises(OutputError, match="changed during the run"):
        with staged(check_out_dir(out, True), True, "t") as tmp:
            (tmp / "metrics.json").write_text("new")
            (out / "mine.txt").write_text("written meanwhile")
    assert (out / "mine.txt").read_text() == "written meanwhile"
    assert (out / "metrics.json").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_two_runs_on_the_same_new_folder_do_not_both_succeed(tmp_path: Path) -> None:
    out = tmp_path / "out"
    first, second = check_out_dir(out, False), check_out_dir(out, False)
    with pytest.raises(OutputError, match="changed during the run"):
        with staged(second, False, "t") as tmp2:
            (tmp2 / "metrics.json").write_text("second")
            with staged(first, False, "t") as tmp1:
                (tmp1 / "metrics.json").write_text("first")
    assert (out / "metrics.json").read_text() == "first"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_write_errors_name_the_path_and_leave_nothing(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with pytest.raises(OutputError, match=r"No space left on device \(\[Errno 28\]\)"):
        with staged(check_out_dir(out, False), False, "t") as tmp:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(tmp / "fig.png"))
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(OutputError, match=rf"^{out / 'fig.png'}: No space"):
        with staged(check_out_dir(out, False), False, "t") as tmp:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(tmp / "fig.png"))


def test_unwritable_places_and_long_names_fail_before_any_work(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(ValueError, match="too long"):
        check_out_dir(tmp_path / ("x" * 250), False)
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="not a folder"):
        check_out_dir(tmp_path / "file" / "out", False)
    monkeypatch.setattr(outdir.os, "access", lambda p, mode: False)
    with pytest.raises(ValueError, match="not writable"):
        check_out_dir(tmp_path / "ro" / "out", False)
    monkeypatch.undo()

    def refused(*args: object, **kwargs: object) -> str:
        raise PermissionError(errno.EACCES, "Permission denied", str(tmp_path))

    monkeypatch.setattr(outdir.tempfile, "mkdtemp", refused)
    assert track(tmp_path / "o", tmp_path) == 1  # the staging folder is made before the run
    err = capsys.readouterr().err
    assert err.startswith(f"error: {tmp_path}: Permission denied") and err.count("\n") == 1


def test_overwrite_through_the_command_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert track(out, tmp_path) == 0
    assert (out / MARKER).is_file()
    assert track(out, tmp_path) == 2
    assert "pass --overwrite" in capsys.readouterr().err
    assert track(out, tmp_path, "--overwrite") == 0
    (out / "mine.txt").write_text("keep me")
    assert track(out, tmp_path, "--overwrite") == 2
    assert (out / "mine.txt").read_text() == "keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "p.csv"]


# --- property: random commands, user edits and interrupts never change an unprotected file ---

FOLDERS = ("a", "b", "a/sub")
actions = st.lists(
    st.one_of(
        st.tuples(st.just("user"), st.sampled_from(FOLDERS), st.sampled_from(("f", "g.txt"))),
        st.tuples(
            st.just("run"),
            st.sampled_from(FOLDERS),
            st.booleans(),  # --overwrite
            st.sampled_from((None, "body", "meanwhile")),  # interrupt, or a user file meanwhile
        ),
    ),
    max_size=12,
)


@settings(max_examples=60, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(actions=actions)
def test_no_file_of_the_user_is_ever_changed(
    tmp_path_factory: pytest.TempPathFactory, actions
) -> None:
    root = tmp_path_factory.mktemp("tree")
    user: dict[str, str] = {}  # every file a user wrote, with its content
    for step, action in enumerate(actions):
        if action[0] == "user":
            _, folder, name = action
            (root / folder).mkdir(parents=True, exist_ok=True)
            path = root / folder / name
            path.write_text(f"user {step}")
            user[path.relative_to(root).as_posix()] = f"user {step}"
            continue
        _, folder, overwrite, event = action
        try:
            target = check_out_dir(root / folder, overwrite)
            with staged(target, overwrite, "t") as tmp:
                (tmp / "metrics.json").write_text(f"run {step}")
                if event == "body":
                    raise KeyboardInterrupt
                if event == "meanwhile":
                    (root / folder).mkdir(parents=True, exist_ok=True)
                    (root / folder / "late.txt").write_text(f"user {step}")
                    user[f"{folder}/late.txt"] = f"user {step}"
        except (ValueError, OutputError, KeyboardInterrupt):
            pass
        for rel, text in user.items():
            assert (root / rel).read_text() == text, (rel, actions)
        assert not [p for p in root.rglob("*.partial")], actions


def test_a_killed_runs_staging_folder_is_swept_by_the_next_run_and_nothing_else(
    tmp_path: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    """SIGKILL inside staged() leaves .out.XXXXXXXX.partial; the next run on the same --out
    deletes it (its owner is dead), and keeps every look-alike that is not provably stale."""
    out = tmp_path / "out"

    def killed_while_writing() -> int:  # a run killed while writing its outputs: no cleanup runs
        with staged(out, False, "track") as tmp:
            (tmp / "run.csv").write_text("half")
            os.kill(os.getpid(), signal.SIGKILL)
        return 0

    log = tmp_path_factory.mktemp("log") / "child.log"  # not in the folder checked below
    assert wait_child(fork_child(killed_while_writing, log), log) == -signal.SIGKILL
    (stale,) = [p.name for p in tmp_path.iterdir()]
    assert stale.startswith(".out.") and stale.endswith(".partial")
    keep = {
        ".out.nofile00.partial": None,  # no owner file: not provably nnpid's
        ".out.alive000.partial": f"{os.getpid()} {outdir._started(os.getpid())}",  # owner lives
        ".out.toolong00.partial": "1 0",  # not the staging name pattern
        ".other.abcdefgh.partial": "1 0",  # another --out's
    }
    for name, owner in keep.items():
        (tmp_path / name).mkdir()
        if owner is not None:
            (tmp_path / name / ".nnpid-owner").write_text(owner)
    (tmp_path / "target").mkdir()
    (tmp_path / "target" / ".nnpid-owner").write_text("1 0")
    (tmp_path / ".out.symlink0.partial").symlink_to(tmp_path / "target")
    before = snapshot(tmp_path)
    with staged(out, False, "track") as tmp:
        (tmp / "run.csv").write_text("whole")
    after = snapshot(tmp_path)
    assert {k for k in before if k.startswith(stale)} and not {k for k in after if stale in k}
    assert {k: v for k, v in before.items() if not k.startswith(stale)} == {
        k: v for k, v in after.items() if not k.startswith("out")
    }
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "run.csv"]
