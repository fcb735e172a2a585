"""Which results folders are ours, and which of their files: the marker, the lock, the old run set aside.

A folder a run writes into carries `.drake-avic` (strict JSON, written atomically, first): the
format, the run's id, its pid, and `files`, every file the run wrote, as paths relative to the
folder (each listed before it is written). `--overwrite` touches only the files a valid marker
lists: it moves them into `.drake-avic-previous/` (beside the old marker) until the new run's
first trial is committed, then deletes them; a run stopped before that commit puts them back.
Nothing else in the folder (a user's notes, a notebook, a data folder) is ever moved or deleted.

`.drake-avic.lock` holds an `fcntl.flock` lock for as long as a run writes into the folder, and
the pid of the run holding it: a second run into the folder fails at once, naming that pid.

Every path read from a marker (and the cell ids of a sweep, `safe_child`) is checked to stay
inside its folder: relative, no `..`, no symlink on the way. Only the standard library here, so
that the command can check a folder before it loads anything heavy.
"""
from __future__ import annotations

import errno
import fcntl
import json
import os
import re
import tempfile
import uuid
from contextlib import contextmanager
from pathlib import Path, PurePosixPath

MARKER = ".drake-avic"
LOCK = ".drake-avic.lock"
PREVIOUS = ".drake-avic-previous"
FORMAT = 1
OURS = (MARKER, LOCK, PREVIOUS)
# What a run writes at the top of its folder, and in trial_K/: an unmarked folder holding one of
# these is a run from before the marker.
RESULT_NAMES = ("summary.json", "learned_state.json", "learned_state.prev.json")
TRIAL_DIR = re.compile(r"trial_\d+")
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")     # one path component as we write them


class FolderError(ValueError):
    """A results folder that is not ours to write or clear, or a hostile path: one line, exit 2."""


def path_problem(folder: Path, rel: object) -> str | None:
    """Why `rel` (read from a file) is not a path of a file inside `folder`, or None: it must be a
    relative POSIX path of plain names (no `..`, no `.`, no leading dot-dot tricks, no backslash),
    not one of our own files, and no component on the way may be a symlink."""
    if not isinstance(rel, str) or not rel:
        return f"{rel!r} is not a path"
    parts = PurePosixPath(rel).parts
    if rel.startswith("/") or "\\" in rel or "\0" in rel or not parts or \
            any(p in (".", "..") or not _NAME.fullmatch(p) for p in parts) or "/".join(parts) != rel:
        return f"{rel!r} is not a plain relative path inside the folder"
    if parts[0] in OURS:
        return f"{rel!r} names the folder's own bookkeeping"
    here = Path(folder)
    for part in parts[:-1]:
        here = here / part
        if here.is_symlink():
            return f"{rel!r} goes through the symlink {part}"
    try:
        Path(folder, rel).parent.resolve().relative_to(Path(folder).resolve())
    except ValueError:
        return f"{rel!r} resolves outside the folder"
    return None


def safe_child(folder: Path, rel: object, what: str) -> Path:
    """folder/rel, `rel` checked by `path_problem`; FolderError (naming `what`) if it fails."""
    if (problem := path_problem(folder, rel)) is not None:
        raise FolderError(f"{what}: {problem}")
    return Path(folder, rel)


# --------------------------------------------------------------------------
# The marker
# --------------------------------------------------------------------------

def _write_json(path: Path, data: dict) -> None:
    """Atomically (a temporary file beside it, then os.replace), strict JSON."""
    text = json.dumps(data, indent=2, allow_nan=False) + "\n"
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)       # as the results beside it (mkstemp makes 0600)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def read_marker(folder: Path, what: str = "") -> dict | None:
    """The folder's marker, checked whole (every listed path inside the folder), or None if it has
    none; FolderError if it is not one of ours."""
    path = Path(folder) / MARKER
    what = what or str(path)
    if not path.exists() and not path.is_symlink():
        return None
    if path.is_symlink() or not path.is_file():
        raise FolderError(f"{what}: {MARKER} is not a plain file")
    try:
        if path.stat().st_size > 10_000_000:
            raise ValueError("over 10 MB")
        data = json.loads(path.read_text(encoding="utf-8"),
                          parse_constant=lambda token: (_ for _ in ()).throw(ValueError(token)))
    except (OSError, ValueError, RecursionError) as exc:
        raise FolderError(f"{what}: {MARKER} is not readable JSON ({type(exc).__name__})") from None
    if not isinstance(data, dict) or type(data.get("format")) is not int or data["format"] != FORMAT:
        raise FolderError(f"{what}: {MARKER} is not a marker of format {FORMAT}")
    if not isinstance(data.get("run_id"), str) or type(data.get("pid")) is not int \
            or not isinstance(data.get("files"), list):
        raise FolderError(f"{what}: {MARKER} lacks run_id, pid or files")
    for rel in data["files"]:
        if (problem := path_problem(folder, rel)) is not None:
            raise FolderError(f"{what}: {MARKER} lists {problem}; delete the folder yourself, or give a new --out")
    return data


def unmarked_results(folder: Path) -> list[str]:
    """The names of a run's results in a folder that has no marker (a run from before it)."""
    folder = Path(folder)
    return sorted(p.name for p in folder.iterdir()
                  if p.name in RESULT_NAMES or (p.is_dir() and TRIAL_DIR.fullmatch(p.name)))


# --------------------------------------------------------------------------
# The lock
# --------------------------------------------------------------------------

def lock_holder(folder: Path) -> int | None:
    """The pid of the run holding the folder's lock (0 if it has not written it yet), or None when
    no run holds it. Takes nothing: a probe before the run's own `RunFolder.lock`."""
    try:
        fd = os.open(Path(folder) / LOCK, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                return None
            text = os.read(fd, 64).decode("ascii", "replace").strip()
            return int(text) if text.isdigit() else 0
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def held_message(what: str, pid: int) -> str:
    """`what` ("--out DIR"): the line for a folder whose lock the run `pid` holds."""
    who = f"pid {pid}" if pid else "a process starting up"
    return f"{what}: another drake-avic run ({who}) is writing into it; wait for it to end, or give another --out"


class RunFolder:
    """A results folder as one run holds it: its lock, its marker and the files it lists, and
    the old run set aside by --overwrite."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.run_id = uuid.uuid4().hex
        self.files: list[str] = []
        self.previous: dict | None = None      # the old run's marker, while its files are set aside
        self._fd: int | None = None

    # The lock ------------------------------------------------------------

    def lock(self, what: str = "") -> None:
        """Take the folder's lock (the folder must exist); FolderError naming the holder if another
        run has it (`what`, as "--out DIR", begins its line)."""
        try:
            fd = os.open(self.folder / LOCK, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
        except OSError as exc:              # a read-only folder or disk, a symlink planted as the lock
            raise FolderError(f"{what or f'--out {self.folder}'}: cannot write in it "
                              f"({exc.strerror or type(exc).__name__})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise FolderError(held_message(what or f"--out {self.folder}", lock_holder(self.folder) or 0)) from None
            raise
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd

    def release(self) -> None:
        """Let the lock go (the lock file stays: removing it could let two runs hold two files)."""
        if self._fd is not None:
            try:
                os.ftruncate(self._fd, 0)
            except OSError:
                pass
            os.close(self._fd)
            self._fd = None

    # The marker ------------------------------------------------------------

    def _write_marker(self) -> None:
        _write_json(self.folder / MARKER, {"format": FORMAT, "tool": "drake-avic", "run_id": self.run_id,
                                          "pid": os.getpid(), "files": self.files})

    def claim(self, overwrite: bool = False, adopt: bool = False, what: str = "") -> None:
        """After `lock`: make the folder this run's, its marker written first. `overwrite`: a
        marked run's files are set aside (`commit`, `restore`); an unmarked run's refused.
        `adopt` (--resume): the run's files stay and stay listed (an unmarked run's result files
        adopted by name). Otherwise the folder must hold no run's results (another run may have
        written into it since it was checked)."""
        what = what or f"--out {self.folder}"
        old = read_marker(self.folder, what)
        if (self.folder / PREVIOUS).exists() or (self.folder / PREVIOUS).is_symlink():
            raise FolderError(f"{what}: holds {PREVIOUS}/, a run set aside by one that was killed; "
                              "look at it, then delete it yourself")
        if adopt:
            self.files = list(old["files"]) if old else _known_files(self.folder)
        elif old is not None and overwrite:
            self._set_aside(old)
        elif old is not None or unmarked_results(self.folder):
            if old is None and overwrite:
                raise FolderError(_unmarked(what, self.folder))
            raise FolderError(f"{what}: another run wrote into it meanwhile (its {MARKER} or results "
                              "are there); give another --out")
        self._write_marker()

    def add(self, path: Path) -> None:
        """List a file this run is about to write (a path inside the folder), marker first;
        FolderError if the path (or the file itself) goes through a symlink out of our hands."""
        rel = Path(path).relative_to(self.folder).as_posix()
        if (problem := path_problem(self.folder, rel)) is not None or (
                Path(path).is_symlink() and (problem := f"{rel!r} is a symlink")):
            raise FolderError(f"{self.folder}: not written, as {problem}")
        if rel not in self.files:
            self.files.append(rel)
            self._write_marker()

    # The old run ------------------------------------------------------------

    def _set_aside(self, old: dict) -> None:
        previous = self.folder / PREVIOUS
        previous.mkdir()
        for rel in old["files"]:
            source = self.folder / rel
            if source.is_file() or source.is_symlink():     # a folder in a file's place stays
                (previous / rel).parent.mkdir(parents=True, exist_ok=True)
                os.rename(source, previous / rel)
                _prune(source.parent, self.folder)
        os.rename(self.folder / MARKER, previous / MARKER)
        self.previous = old

    def commit(self) -> None:
        """The new run's first trial is committed: the old run's files set aside are deleted."""
        if self.previous is None:
            return
        previous = self.folder / PREVIOUS
        for rel in self.previous["files"]:
            path = previous / rel
            if path.is_file() or path.is_symlink():
                path.unlink()
                _prune(path.parent, previous)
        (previous / MARKER).unlink(missing_ok=True)
        _prune(previous, self.folder)
        self.previous = None

    def restore(self) -> None:
        """Put the old run back (after `discard`): its files, its marker."""
        if self.previous is None:
            return
        previous = self.folder / PREVIOUS
        for rel in self.previous["files"]:
            path = previous / rel
            if path.is_file() or path.is_symlink():
                target = self.folder / rel
                target.parent.mkdir(parents=True, exist_ok=True)
                if not target.exists() and not target.is_symlink():
                    os.rename(path, target)
                    _prune(path.parent, previous)
        os.replace(previous / MARKER, self.folder / MARKER)
        _prune(previous, self.folder)
        self.previous = None

    # This run's files ------------------------------------------------------------

    def discard(self, under: str = "") -> None:
        """Delete the files this run listed (only those `under` a subfolder when given) and the
        folders they leave empty; the marker follows the list, removed when nothing is left."""
        keep = []
        for rel in self.files:
            if under and not rel.startswith(under.rstrip("/") + "/"):
                keep.append(rel)
                continue
            path = self.folder / rel
            if path.is_file() or path.is_symlink():
                path.unlink()
                _prune(path.parent, self.folder)
        self.files = keep
        if keep or under:
            self._write_marker()
        else:
            (self.folder / MARKER).unlink(missing_ok=True)


def _prune(folder: Path, top: Path) -> None:
    """Remove `folder` and its parents up to (not including) `top` while they are empty."""
    folder, top = Path(folder), Path(top)
    while folder != top and top in folder.parents:
        try:
            folder.rmdir()
        except OSError:
            return
        folder = folder.parent


def _known_files(folder: Path) -> list[str]:
    """An unmarked run's files, by the names a run writes (for --resume of a run from before the
    marker): the top's results and figures, each trial_K/'s log, figure and replay."""
    names = [*RESULT_NAMES, "replay.html", "contact_learning.png", "error.log"]
    files = [n for n in names if (folder / n).is_file() and not (folder / n).is_symlink()]
    for trial in sorted(p for p in folder.iterdir() if p.is_dir() and not p.is_symlink()
                        and TRIAL_DIR.fullmatch(p.name)):
        files += [f"{trial.name}/{n}" for n in ("log.npz", "overview.png", "replay.html")
                  if (trial / n).is_file() and not (trial / n).is_symlink()]
    return files


def _unmarked(what: str, folder: Path) -> str:
    return (f"{what}: holds results without a {MARKER} marker (a run from before this version, or not "
            f"ours: {', '.join(unmarked_results(folder)) or 'other files'}); --overwrite clears only "
            "what a marked run wrote: delete the folder yourself, or give a new --out")


def overwrite_problem(folder: Path, what: str) -> str | None:
    """Why --overwrite may not clear the non-empty `folder`, or None: it must carry a valid marker
    (paths checked), or hold nothing but our bookkeeping."""
    try:
        marker = read_marker(folder, what)
    except FolderError as exc:
        return str(exc)
    if marker is not None:
        return None
    if unmarked_results(folder):
        return _unmarked(what, folder)
    if any(p.name not in OURS for p in folder.iterdir()):
        return (f"{what}: --overwrite clears only a results folder of ours (one with a {MARKER} marker), "
                f"and {folder} has none; delete what is in it yourself, or give a new --out")
    return None


@contextmanager
def writing(folder: Path, files, overwrite: bool = False, what: str = ""):
    """For a writer that keeps no marker of its own (`--robot lcm`): in the block `folder` is
    locked and claimed, `files` (relative paths) listed in its marker. An exception in the block
    removes them and puts back the run set aside by `overwrite` (and the folder, if made here and
    empty again); else the run set aside is deleted."""
    folder = Path(folder)
    created = next((p for p in (*reversed(folder.absolute().parents), folder.absolute()) if not p.exists()), None)
    folder.mkdir(parents=True, exist_ok=True)
    owned = RunFolder(folder)
    try:
        owned.lock(what)
        owned.claim(overwrite=overwrite, what=what)
    except BaseException:
        owned.release()
        _remove_made(folder, created)
        raise
    try:
        for rel in files:
            owned.add(folder / rel)
        yield owned
    except BaseException:
        owned.discard()
        owned.restore()
        owned.release()
        _remove_made(folder, created)
        raise
    else:
        owned.commit()
    finally:
        owned.release()


def _remove_made(folder: Path, created: Path | None) -> None:
    """Remove `folder` and its parents up to `created` (the outermost made), while they hold
    nothing but our lock file."""
    if created is None:
        return
    here = folder.absolute()
    while True:
        try:
            (here / LOCK).unlink(missing_ok=True) if [p.name for p in here.iterdir()] == [LOCK] else None
            here.rmdir()
        except OSError:
            return
        if here == created:
            return
        here = here.parent


def note_written(folder: Path, paths) -> None:
    """Add files written into a marked folder after its run (`error.log`, `export`'s logs) to its
    marker, so that --overwrite replaces them with the rest; nothing when the folder has no valid
    marker, or another run holds it."""
    folder = Path(folder)
    if lock_holder(folder) is not None:
        return
    try:
        marker = read_marker(folder)
    except FolderError:
        return
    if marker is None:
        return
    files = list(marker["files"])
    for path in paths:
        try:
            rel = Path(path).resolve().relative_to(folder.resolve()).as_posix()
        except ValueError:
            continue
        if rel not in files and path_problem(folder, rel) is None:
            files.append(rel)
    if files != marker["files"]:
        _write_json(folder / MARKER, {**marker, "files": files})
