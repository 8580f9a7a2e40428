"""Scene files: TOML in, a checked description out, a :class:`Scene` built from it.

The schema is in docs/cli.md ("Scene files").  :func:`load` checks the
whole file before anything is built: every unknown key, wrong type or bad
value is reported at once, each line naming the file, the key path
(``particles#2.count`` is the key ``count`` of the second ``[[particles]]``
block) and a fix.

Where each check lives
----------------------
* :func:`load`: the schema (keys, types, ranges: :mod:`.schema`, through the
  checks of :mod:`fastparticles._checks`, the ones the Scene API runs), the
  cross-references (pins within their block, spring pairs within the
  scene), the sizes in Python integers (a grid shape cannot wrap around in
  int64) against the machine's memory (:func:`memory_needed`,
  :func:`memory_limit`) before anything of that size is allocated, and
  referenced files (``kind = "file"``, :mod:`.files`), header first, then
  contents;
* :func:`build`: everything that depends on the scene's dtype (positions,
  velocities or parameters that overflow float32, masses whose 1/mass is not
  finite): the Scene API checks those as it builds, and its refusal is
  reported under the key that set the value, with the same message whoever
  builds (``fastparticles validate`` through :func:`check`, ``run``, ``batch``).

Particle kinds are one table (:data:`.kinds.KINDS`): kind -> keys, size,
builder.
"""

import os
import stat
import tomllib

import numpy as np

from . import files  # noqa: F401 - scenefile.files: the referenced-file reader
from .build import build
from .kinds import KINDS, block_size, particle_block
from .loaded import LoadedScene, load_scene
# The schema tables are re-exported for tests that walk every key.
from .schema import (BLOCKS, COMMON, MAX_STEPS, SECTIONS, TOP, RunSettings, SceneFileError,
                     SceneSpec, check_table, defaults, run_settings)
from .sizes import (FALLBACK_MEMORY, memory_limit, memory_needed, neighbors_per_particle,
                    size_text)

__all__ = ["SceneFileError", "SceneSpec", "RunSettings", "load", "loads", "build", "check",
           "memory_needed", "memory_limit", "neighbors_per_particle", "MAX_STEPS",
           "MAX_FILE_BYTES", "FALLBACK_MEMORY",
           "KINDS", "LoadedScene", "load_scene"]

#: Largest scene file read [bytes]: a path to /dev/zero or a huge file is
#: refused instead of filling the memory.
MAX_FILE_BYTES = 256 * 2 ** 20


def _parse(text, path):
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneFileError(path, [f"not valid TOML: {e}"]) from None
    except RecursionError:  # tomllib parses nested arrays and tables recursively
        raise SceneFileError(path, ["not a scene file: arrays or tables nested hundreds of "
                                    "levels deep; a scene file needs at most 3 levels"]) from None


def _sections(doc, problems):
    from .. import _checks
    from .._checks import near, show

    for key in doc:
        if key not in TOP:
            problems.append(f"{key}: unknown section{near(key, TOP)}; "
                            f"valid sections: {', '.join(TOP)}")
    sections = {}
    for name, schema in SECTIONS.items():
        if name in doc:
            if not isinstance(doc[name], dict):
                problems.append(f"{name}: must be a table [{name}], got {show(doc[name])}")
                continue
            sections[name] = check_table(doc[name], schema, f"{name}.", problems)
    box = sections.get("box", {})
    if "lo" in box and "hi" in box:  # a cross-reference: hi > lo (the rule of fp.Box)
        try:
            _checks.open_box(box["lo"], box["hi"], "box")
        except ValueError as e:
            problems.append(f"{e}; e.g. hi = {SECTIONS['box']['hi'][2]}")
    return sections


def _blocks(doc, problems):
    blocks = {}
    for name in ("particles", *BLOCKS):
        raw = doc.get(name, [])
        if not isinstance(raw, list) or not all(isinstance(b, dict) for b in raw):
            problems.append(f"{name}: must be [[{name}]] blocks (an array of tables), "
                            f"write [[{name}]] instead of [{name}]")
            raw = []
        blocks[name] = []
        for i, table in enumerate(raw, start=1):
            where = f"{name}#{i}."
            b = particle_block(table, where, problems) if name == "particles" else \
                check_table(table, BLOCKS[name], where, problems)
            if b is not None:
                blocks[name].append(b)
    return blocks


def _sizes(blocks, dtype, base, problems, sections):
    """Size every block; refuse a scene bigger than the memory.  Returns the
    blocks that may be read (sized, whole and within the memory)."""
    from .. import _checks

    n = n_springs = read = 0
    sized = []
    for i, b in enumerate(blocks["particles"], start=1):
        where = f"particles#{i}."
        found = block_size(b, base, where, problems)
        if found is None:
            continue
        size, springs, nbytes = found
        b["size"], b["first"] = size, n
        n, n_springs, read = n + size, n_springs + springs, read + nbytes
        sized.append((size, where, b))
    for i, s in enumerate(blocks["springs"], start=1):
        n_springs += len(s.get("pairs", []))
        try:
            _checks.pairs(s.get("pairs", []), f"springs#{i}.pairs", n,
                          ", numbered across [[particles]] blocks in file order")
        except ValueError as e:
            problems.append(str(e))
    radii = [b["radius"] for b in blocks["particles"] if "radius" in b]
    nbrs = neighbors_per_particle(sections.get("lennard_jones"), sections.get("contact"),
                                  radii, n)
    need, limit = memory_needed(n, n_springs, dtype, read, nbrs), memory_limit()
    if need <= limit:
        return [(where, b) for _, where, b in sized]
    size, where, b = max(sized, key=lambda t: t[0], default=(0, "springs", None))
    key = KINDS[b["kind"]].size_key if b is not None else ""
    problems.append(f"{where}{key}: the scene needs about {size_text(need)} of memory "
                    f"({n} particles, {n_springs} springs"
                    + (f", about {nbrs} neighbours each" if nbrs else "")
                    + f"; this block has {size}), more "
                    f"than this machine's {size_text(limit)}; use fewer particles")
    return []


def _contact_needs_radii(sections, blocks, problems):
    """[contact] acts only on spheres: without a radius it would silently do nothing."""
    parts = blocks["particles"]
    if "contact" in sections and parts and all(b.get("radius", 1.0) == 0 for b in parts):
        problems.append("contact: no [[particles]] block has a radius > 0, so no two particles "
                        "can touch; add e.g. radius = 0.05 to a block, or delete [contact]")


def loads(text, path="<scene>"):
    """Check a scene file's text; returns a :class:`SceneSpec`.

    Raises :class:`SceneFileError` listing every problem found before
    building (see the module's notes; :func:`check` builds too).
    Referenced files are read here, after the memory check; their arrays
    are kept in the spec for :func:`build`.
    """
    doc = _parse(text, path)
    problems = []
    sections = _sections(doc, problems)
    run = run_settings(doc, sections.get("run", {}), problems)
    blocks = _blocks(doc, problems)
    _contact_needs_radii(sections, blocks, problems)
    dtype = np.dtype(sections.get("scene", {}).get("dtype", "float64"))
    base = os.path.dirname(os.path.abspath(path))
    for where, b in _sizes(blocks, dtype, base, problems, sections):
        if b["kind"] == "file" and b["whole"]:
            files.read(b, base, where, problems)
    for b in blocks["particles"]:
        b.pop("headers", None)
        b.pop("whole", None)
    if problems:
        raise SceneFileError(path, problems)
    return SceneSpec(path=str(path), scene=sections.get("scene", defaults("scene")), run=run,
                     gravity=sections.get("gravity"), drag=sections.get("drag"),
                     box=sections.get("box"), lennard_jones=sections.get("lennard_jones"),
                     contact=sections.get("contact"),
                     particles=blocks["particles"], springs=blocks["springs"],
                     planes=blocks["planes"])


def _read_regular(path):
    """The bytes of the regular file ``path``, at most :data:`MAX_FILE_BYTES`.

    Opened without blocking (a FIFO would block the open, and its read would
    wait for a writer for ever), then the opened descriptor is checked, so a
    path swapped after a check cannot slip a FIFO or device in; the size is
    taken from it before anything is read (/dev/zero never ends).
    """
    too_big = [f"larger than {size_text(MAX_FILE_BYTES)}; not a scene file (put large data "
               "in a kind = \"file\" block)"]
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    except OSError as e:
        raise SceneFileError(path, [f"cannot read the file: {e.strerror}"]) from None
    except ValueError as e:  # a NUL in the path
        raise SceneFileError(path, [f"cannot read the file: {e}"]) from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            what = "a directory" if stat.S_ISDIR(st.st_mode) else \
                "a FIFO" if stat.S_ISFIFO(st.st_mode) else "a device or other special file"
            raise SceneFileError(path, [f"not a regular file ({what}); give the path of a "
                                        "scene file (.toml)"])
        if st.st_size > MAX_FILE_BYTES:
            raise SceneFileError(path, too_big)
        chunks, left = [], MAX_FILE_BYTES + 1
        while left > 0:
            chunk = os.read(fd, min(left, 2 ** 20))
            if not chunk:
                break
            chunks.append(chunk)
            left -= len(chunk)
    except OSError as e:
        raise SceneFileError(path, [f"cannot read the file: {e.strerror}"]) from None
    finally:
        os.close(fd)
    raw = b"".join(chunks)
    if len(raw) > MAX_FILE_BYTES:  # grew while being read
        raise SceneFileError(path, too_big)
    return raw


def load(path):
    """Read and check the scene file at ``path``; returns a :class:`SceneSpec`.

    Raises :class:`SceneFileError` for everything that can be known before
    building (:func:`check` builds too).
    """
    raw = _read_regular(path)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SceneFileError(path, [f"not UTF-8 text ({e}); save it as UTF-8"]) from None
    return loads(text, path)


def check(path):
    """Everything ``fastparticles run`` checks, without stepping; returns the spec.

    :func:`load`, then :func:`build` (once the memory check has passed, so
    it is affordable): the Scene API's own checks run, so no disagreement
    between the two is possible: ``validate`` that calls it says "ok" only
    for files that ``run`` builds, and refuses the others with ``run``'s
    message.  Raises :class:`SceneFileError`.
    """
    spec = load(path)
    build(spec)
    return spec
