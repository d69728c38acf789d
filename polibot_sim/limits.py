"""Limits on what polibot_sim reads and runs, named once, here (issue 26).

Every input is bounded in time and memory before it is used, and an input past a limit is refused with one line
naming the file and the limit (:class:`LimitError`, a :class:`~polibot_sim.errors.UserError`: exit status 2):

* **regular files only**: a config, a profile, a bag's ``metadata.yaml`` and its storage files are read only when
  ``os.stat`` says they are regular files; a FIFO, a device or a socket is refused before it is opened (opening a
  FIFO for reading blocks until a writer comes; ``/dev/zero`` never ends);
* **sizes**: :data:`MAX_TEXT_BYTES` for a YAML input, :data:`MAX_STORAGE_BYTES` for one storage file of a bag
  (the reader holds a bag's messages in memory);
* **YAML**: at most :data:`MAX_YAML_DEPTH` nested collections (deeper gives Python's RecursionError), no
  aliases (``*name``: an alias bomb, "billion laughs", is a few lines that expand to gigabytes wherever its value
  is copied or printed) and no merge keys (``<<:``), integers of at most :data:`MAX_INT_DIGITS` digits; a file
  that is not UTF-8 text is refused as such;
* **MCAP chunks**: a chunk is decompressed to at most the size it declares, and it may declare at most
  :data:`MAX_MCAP_CHUNK_BYTES`, or :data:`MAX_MCAP_INFLATION` times its compressed size (a chunk that declares
  more, or inflates past what it declares, is corrupt: skipped and said, as a bad CRC is);
* **terrain grids** from a bag's ``polibot_sim.terrain_params``: at most :data:`MAX_TERRAIN_SAMPLES` height-field
  samples, :data:`MAX_STRIPS` strips and :data:`MAX_ISO_TERMS` profile terms, every value a finite number of at
  most :data:`MAX_TERRAIN_VALUE` (:func:`polibot_sim.validation.replay_sim.check_terrain_params`);
* **world files and heightmaps**: at most :data:`MAX_WORLD_POSTS` posts, a heightmap file of at most
  :data:`MAX_HEIGHTMAP_BYTES` and :data:`MAX_HEIGHTMAP_PIXELS` pixels (and as many samples of a DEM resampled)
  (:mod:`polibot_sim.terrain.vineyard`, :mod:`polibot_sim.terrain.heightmap`);
* **2-D worlds**: a grid spacing in :data:`WORLD_RESOLUTION`, a height-field window of at most
  :data:`MAX_WINDOW_SAMPLES` a side, at most :data:`MAX_WINDOW_TILES` tiles cached, an ISO 8608 2-D field of at most
  :data:`MAX_ISO2D_WAVES` waves (:mod:`polibot_sim.terrain.window`, :mod:`polibot_sim.terrain.iso2d`);
* **workers**: a ``--workers`` count above the machine's CPUs (``os.cpu_count()``) is cut to them, with a note
  (:func:`cap_workers`); the pools' worker processes end when their parent does, however it ends (:func:`pool`).
"""
from __future__ import annotations

import os
import stat
import threading
from typing import Any

from .errors import UserError

MiB = 1 << 20
#: bytes: a config, a profile or a metadata.yaml (the bundled config is 30 KB)
MAX_TEXT_BYTES = 16 * MiB
#: nested YAML collections (the bundled config nests 4 deep)
MAX_YAML_DEPTH = 64
#: digits of a YAML integer (Python refuses to parse more than 4300; a float's range ends near 10^308 anyway)
MAX_INT_DIGITS = 400
#: bytes: one storage file (.mcap, .db3) of a bag
MAX_STORAGE_BYTES = 2048 * MiB
#: bytes: what one MCAP chunk may declare (and inflate to)
MAX_MCAP_CHUNK_BYTES = 256 * MiB
#: how many times its compressed size one MCAP chunk may declare (with 1 MiB of slack for small chunks)
MAX_MCAP_INFLATION = 1000
#: height-field samples of a terrain built from a bag's terrain parameters (the bundled terrains: < 2,000)
MAX_TERRAIN_SAMPLES = 200_000
#: strips of the rigid-strips terrain built from a bag's terrain parameters (the paper's track: 24)
MAX_STRIPS = 1000
#: samples x waves of an ISO 8608 profile built from a bag's terrain parameters (the paper-table run: 2e5)
MAX_ISO_TERMS = 20_000_000
#: metres or any other magnitude of one terrain parameter
MAX_TERRAIN_VALUE = 1.0e6
#: posts of a world file's rows (polibot_sim.terrain.vineyard; the shipped vineyard: 210)
MAX_WORLD_POSTS = 100_000
#: bytes: a heightmap file (a PNG or a GeoTIFF DEM)
MAX_HEIGHTMAP_BYTES = 512 * MiB
#: pixels of a heightmap, and samples of the grid a GeoTIFF is resampled onto (4097 x 4097: Gazebo's largest
#: usual heightmap; 16.8 M float64 samples are 134 MB)
MAX_HEIGHTMAP_PIXELS = 4097 * 4097
#: samples a side of a 2-D world's height-field window (polibot_sim.terrain.window; 513 x 513 float32: 1 MiB)
MAX_WINDOW_SAMPLES = 513
#: lattice tiles (32 x 32 float64, 8 KiB each) a 2-D world keeps cached (polibot_sim.terrain.window.Lattice)
MAX_WINDOW_TILES = 2048
#: m: a 2-D world's grid spacing (polibot_sim.terrain.worlds2d), from .. to
WORLD_RESOLUTION = (0.005, 0.5)
#: plane waves of an ISO 8608 2-D field (polibot_sim.terrain.iso2d: strata x waves a stratum; the default 3072)
MAX_ISO2D_WAVES = 65536


class LimitError(UserError):
    """An input past one of this module's limits, or one of a kind that is never read (a FIFO, a device)."""


# -- files --------------------------------------------------------------------------------------------------------
def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"), (stat.S_ISDIR, "a folder")):
        if test(mode):
            return name
    return "not a regular file"


def special(path) -> str | None:
    """What *path* is when it exists and is not a regular file or a folder (a FIFO, a device, a socket), else None.
    Links are followed; nothing is opened."""
    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):
        return None
    return None if stat.S_ISREG(mode) or stat.S_ISDIR(mode) else _kind(mode)


def regular_file(path, what: str, limit: int | None = None) -> os.stat_result:
    """``os.stat`` of *path*, checked to be a regular file of at most *limit* bytes, before anything opens it;
    LimitError (one line naming *what* and the path) otherwise.  An absent path raises FileNotFoundError."""
    st = os.stat(path)
    if not stat.S_ISREG(st.st_mode):
        raise LimitError(f"{what} '{path}' is {_kind(st.st_mode)}; only regular files are read")
    if limit is not None and st.st_size > limit:
        raise LimitError(f"{what} '{path}' is {st.st_size} bytes, over the limit of {limit} bytes for {what}s "
                         "(polibot_sim.limits)")
    return st


def read_bytes(path, what: str, limit: int) -> bytes:
    """The bytes of the regular file *path*, at most *limit* of them (checked before and while reading)."""
    regular_file(path, what, limit)
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0))
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):  # replaced between the stat and the open
            raise LimitError(f"{what} '{path}' is {_kind(os.fstat(fd).st_mode)}; only regular files are read")
        with os.fdopen(fd, "rb", closefd=False) as f:
            data = f.read(limit + 1)
    finally:
        os.close(fd)
    if len(data) > limit:
        raise LimitError(f"{what} '{path}' is over the limit of {limit} bytes for {what}s (polibot_sim.limits)")
    return data


def read_text(path, what: str, limit: int = MAX_TEXT_BYTES) -> str:
    """:func:`read_bytes`, decoded as UTF-8; a file that is not UTF-8 text (binary) is refused in one line."""
    data = read_bytes(path, what, limit)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise LimitError(f"{what} '{path}' is not a text file (not UTF-8 at byte {err.start}: binary?); "
                         f"expected YAML") from None
    if "\x00" in text:
        raise LimitError(f"{what} '{path}' is not a text file (it holds NUL bytes); expected YAML")
    return text


# -- YAML -------------------------------------------------------------------------------------------------------
def _loader_base():
    import yaml

    class LimitedLoader(yaml.SafeLoader):
        """YAML's safe loader within this module's limits: no aliases, no merge keys, at most MAX_YAML_DEPTH
        nested collections, integers of at most MAX_INT_DIGITS digits (LimitError otherwise, with the line)."""

        _depth = 0

        def compose_node(self, parent, index):
            ev = self.peek_event()
            line = ev.start_mark.line + 1 if ev.start_mark is not None else 0
            if isinstance(ev, yaml.AliasEvent):
                raise LimitError(f"line {line}: a YAML alias (*{ev.anchor}) is not allowed (limit: no aliases or "
                                 "merge keys, which can expand to gigabytes); write the values out")
            nested = isinstance(ev, (yaml.SequenceStartEvent, yaml.MappingStartEvent))
            if nested:
                self._depth += 1
                if self._depth > MAX_YAML_DEPTH:
                    raise LimitError(f"line {line}: YAML nested more than {MAX_YAML_DEPTH} deep (limit: "
                                     f"{MAX_YAML_DEPTH} nested lists or mappings)")
            try:
                return super().compose_node(parent, index)
            finally:
                if nested:
                    self._depth -= 1

        def flatten_mapping(self, node):
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    raise LimitError(f"line {key_node.start_mark.line + 1}: a YAML merge key (<<) is not allowed "
                                     "(limit: no aliases or merge keys); write the keys out")
            return super().flatten_mapping(node)

        def construct_yaml_int(self, node):
            digits = sum(c.isdigit() for c in str(node.value))
            if digits > MAX_INT_DIGITS:
                raise LimitError(f"line {node.start_mark.line + 1}: an integer of {digits} digits (limit: "
                                 f"{MAX_INT_DIGITS} digits)")
            return super().construct_yaml_int(node)

    LimitedLoader.add_constructor("tag:yaml.org,2002:int", LimitedLoader.construct_yaml_int)
    return LimitedLoader


_LOADER = None


def limited_loader():
    """The :class:`yaml.SafeLoader` subclass of these limits (the config's strict loader derives from it)."""
    global _LOADER
    if _LOADER is None:
        _LOADER = _loader_base()
    return _LOADER


def load_yaml(text: str, where: str, loader=None) -> Any:
    """*text* parsed by *loader* (default :func:`limited_loader`); a limit or malformed YAML raises one line that
    starts with *where* (LimitError or UserError)."""
    import yaml
    try:
        return yaml.load(text, Loader=loader or limited_loader())  # noqa: S506 - a SafeLoader subclass
    except LimitError as err:
        raise LimitError(f"{where}: {err}") from None
    except RecursionError:
        raise LimitError(f"{where}: YAML nested too deep (limit: {MAX_YAML_DEPTH} nested lists or mappings)") \
            from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        if isinstance(err, yaml.constructor.ConstructorError) and "tag" in str(err.problem):
            tag = str(err.problem).split("tag", 1)[1].strip(" '")
            raise UserError(f"{where}{at}: YAML tags are not allowed (found {tag!r}); give plain values") from None
        problem = getattr(err, "problem", None) or type(err).__name__
        raise UserError(f"{where} is not valid YAML{at} ({' '.join(str(problem).split())[:160]})") from None
    except (ValueError, OverflowError) as err:  # a number YAML's resolvers take that Python cannot hold
        raise LimitError(f"{where}: a value Python cannot hold ({' '.join(str(err).split())[:160]})") from None


def read_yaml(path, what: str) -> Any:
    """The YAML file *path* (a regular file of at most MAX_TEXT_BYTES, UTF-8), parsed within these limits."""
    return load_yaml(read_text(path, what), f"{what} '{path}'")


# -- processes -----------------------------------------------------------------------------------------------------
def cpus() -> int:
    """The CPUs this process may run on (its affinity mask where the system has one, else os.cpu_count())."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def cap_workers(n: int, option: str = "--workers") -> tuple[int, str | None]:
    """*n* worker processes, at most the machine's CPUs: (count, the note saying so when *n* was cut)."""
    c = cpus()
    if n > c:
        return c, f"{option} {n}: this machine has {c} CPUs; running {c} worker processes (limit: one a CPU)"
    return n, None


def _watch_parent(parent: int) -> None:
    """In a worker: end the process once its parent is gone (re-parented: getppid changes), removing the
    temporaries of writes under way (polibot_sim.common.atomic_write)."""
    import time

    from .common import remove_pending_temporaries
    while os.getppid() == parent:
        time.sleep(0.25)
    remove_pending_temporaries()
    os._exit(143)


def _worker_init(parent: int) -> None:
    """A pool worker's start: it dies with its parent.  A watcher thread rather than PR_SET_PDEATHSIG: the
    parent-death signal follows the *thread* that forked the worker, and a pool may start its workers from any
    thread; a SIGTERM from outside removes the temporaries of writes under way too."""
    import signal

    from .common import remove_pending_temporaries

    def _term(signum, frame):
        remove_pending_temporaries()
        os._exit(128 + signum)
    signal.signal(signal.SIGTERM, _term)
    if os.getppid() != parent:
        os._exit(143)
    threading.Thread(target=_watch_parent, args=(parent,), name="polibot-parent-watch", daemon=True).start()


def pool(workers: int):
    """A ProcessPoolExecutor of *workers* processes (at most the machine's CPUs) that end when their parent does:
    on SIGTERM, SIGINT or SIGKILL of the parent, no worker is left (within a second)."""
    from concurrent.futures import ProcessPoolExecutor
    return ProcessPoolExecutor(max_workers=max(1, min(workers, cpus())), initializer=_worker_init,
                               initargs=(os.getpid(),))


def path_text(p) -> str:
    """A path for a one-line message: control characters (a newline in a name) escaped."""
    s = str(p)
    return s if s.isprintable() else s.encode("unicode_escape", "backslashreplace").decode("ascii")


__all__ = ["LimitError", "MAX_TEXT_BYTES", "MAX_YAML_DEPTH", "MAX_INT_DIGITS", "MAX_STORAGE_BYTES",
           "MAX_MCAP_CHUNK_BYTES", "MAX_MCAP_INFLATION", "MAX_TERRAIN_SAMPLES", "MAX_STRIPS", "MAX_ISO_TERMS",
           "MAX_TERRAIN_VALUE", "MAX_WORLD_POSTS", "MAX_HEIGHTMAP_BYTES", "MAX_HEIGHTMAP_PIXELS",
           "MAX_WINDOW_SAMPLES", "MAX_WINDOW_TILES", "WORLD_RESOLUTION", "MAX_ISO2D_WAVES", "special",
           "regular_file", "read_bytes", "read_text", "limited_loader", "load_yaml", "read_yaml", "cpus",
           "cap_workers", "pool", "path_text"]
