"""Files written so that nothing is ever lost or half-written (no rclpy).

``write_text_atomic`` writes to a temporary file in the target's folder, flushes it to disk and
renames it over the target: a reader sees the old file or the new one, never a part.
"""
from __future__ import annotations

import os
from pathlib import Path


#: The environment variable naming the project's config folder (default: ./config).
CONFIG_ENV = "CUBE_SORTER_CONFIG"


def config_path(*parts: str) -> str:
    """A path under the project's config folder: ``$CUBE_SORTER_CONFIG/<parts>`` (default ``config/``)."""
    return os.path.join(os.environ.get(CONFIG_ENV, "config"), *parts)


def default_scene_file() -> str:
    """The scene the nodes use when none is given: ``config/scenes/default.yaml``."""
    return config_path("scenes", "default.yaml")


def check_writable_dir(path: str | os.PathLike, what: str) -> Path:
    """``path`` as a directory this process can write into (made if missing); ValueError naming
    ``what`` and the reason otherwise (checked at start, not when the first file is due)."""
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
        probe = p / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise ValueError(f"{what} '{p}' is not a writable directory: {exc.strerror or exc}") from None
    return p


def write_text_atomic(path: str | os.PathLike, text: str, make_parents: bool = True) -> Path:
    """``text`` written atomically as UTF-8 (``write_bytes_atomic``)."""
    return write_bytes_atomic(path, text.encode("utf-8"), make_parents)


def write_bytes_atomic(path: str | os.PathLike, data: bytes, make_parents: bool = True) -> Path:
    """``data`` (an encoded image, say) written as ``write_text_atomic`` writes text: into a
    temporary file in the target's folder, flushed to disk, then renamed over the target. The
    file gets the mode a plain ``open`` gives (0666 less the umask, as ``cv2.imwrite``'s)."""
    target = Path(path)
    if not target.parent.is_dir():
        if not make_parents:
            raise OSError(f"directory {target.parent} does not exist")
        target.parent.mkdir(parents=True, exist_ok=True)
    partial = target.with_name(f".{target.name}.{os.urandom(6).hex()}.tmp")
    try:
        with open(partial, "xb") as fh:   # x: a new file, never someone else's
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        partial.replace(target)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    return target


def read_yaml_file(path: str | os.PathLike, error: type[Exception], missing_hint: str):
    """The parsed YAML document of ``path``; ``error(message)`` when the file is missing
    (the message ends with ``missing_hint``, what to do) or is not valid YAML."""
    import yaml

    p = Path(path)
    if not p.is_file():
        raise error(f"'{p}' does not exist: {missing_hint}")
    try:
        return yaml.safe_load(p.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise error(f"{p}: not valid YAML ({str(exc).splitlines()[0]})") from None


class JsonLinesLog:
    """An append-only log of JSON documents, one per line, each flushed as it is written, so
    a run that is killed keeps every line it finished (a reader skips a torn last line).

    Raises OSError at construction when ``path`` cannot be opened for appending. A write that
    fails later (a full disk) is no reason to stop the process that logs: the log ends there,
    ``warn`` (a logger's method) gets one line saying so, and ``error`` keeps it.
    """

    def __init__(self, path: str | os.PathLike, warn=None):
        import json

        self._dumps = json.dumps
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "a", encoding="utf-8")
        self.lines = 0
        self.error = ""
        self._warn = warn

    def write(self, document: dict) -> bool:
        """Append ``document``; False (and nothing written from then on) once a write has failed."""
        if self.error:
            return False
        try:
            self._fh.write(self._dumps(document, separators=(",", ":")) + "\n")
            self._fh.flush()
        except OSError as exc:
            self.error = f"{self.path}: not written from line {self.lines + 1} on: {exc.strerror or exc}"
            if self._warn is not None:
                self._warn(self.error)
            return False
        self.lines += 1
        return True

    def close(self) -> None:
        if not self._fh.closed:
            try:
                self._fh.close()
            except OSError:   # the write that failed already said why
                pass


def read_json_lines(path: str | os.PathLike) -> list[dict]:
    """The documents of a JsonLinesLog; a line that is not JSON (torn by a kill) is skipped."""
    import json

    out = []
    p = Path(path)
    if not p.is_file():
        return out
    for line in p.read_text(encoding="utf-8").splitlines():
        if not line.strip():
            continue
        try:
            doc = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(doc, dict):
            out.append(doc)
    return out
