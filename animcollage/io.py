"""Reading and writing mesh animations: OBJ frame folders, ``.npz``, ``.pc2`` and ``.mdd`` caches.

Every reader returns a validated :class:`~animcollage.animation.MeshAnimation` or raises
:class:`~animcollage.errors.InputError` naming the file (and line or frame). Writers go
through :func:`atomic_output`, so a failed write never leaves a partial file.
"""

import contextlib
import os
import re
import tempfile
import warnings
from pathlib import Path

import numpy as np

from .animation import MeshAnimation
from .errors import InputError

SCENE_FILES = (".blend", ".fbx", ".glb", ".gltf", ".abc", ".usd", ".usdc", ".usda")
"""Suffixes of the scene files ``bake`` reads through Blender's own importers (not the core)."""

_PC2_MAGIC = b"POINTCACHE2\0"
_PC2_HEADER = np.dtype([("magic", "S12"), ("version", "<i4"), ("points", "<i4"),
                        ("start", "<f4"), ("rate", "<f4"), ("samples", "<i4")])


@contextlib.contextmanager
def atomic_output(path):
    """Yield a temporary path beside ``path``; rename it onto ``path`` only if the block succeeds.

    The temporary name keeps the suffix of ``path`` (numpy and Blender look at it).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes files private; outputs get the usual mode
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


# ----------------------------------------------------------------------------- OBJ

def _natural_key(path: Path):
    return [int(s) if s.isdigit() else s.lower() for s in re.split(r"(\d+)", path.name)]


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror or e})") from None


def _numbers(body, dtype=float) -> np.ndarray:
    """All numbers of the byte strings ``body``, parsed at C speed; a short result means a bad token.

    At a bad token numpy 1.x stops with a DeprecationWarning (returning the numbers before it) and
    numpy 2.x raises ValueError; both come out short here (empty for numpy 2), so the caller's
    line-by-line pass finds and names the bad line.
    """
    if not body:
        return np.zeros(0, dtype)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        try:
            return np.fromstring(b" ".join(body), sep=" ", dtype=dtype)
        except ValueError:
            return np.zeros(0, dtype)


def _obj_vertices(lines, path: Path) -> np.ndarray:
    """(V, 3) float from the ``v`` lines of an OBJ (extra components such as w or colours are ignored)."""
    body = [ln[2:] for ln in lines if ln.startswith(b"v ")]
    flat = _numbers(body)
    if len(flat) == 3 * len(body):
        return flat.reshape(-1, 3)
    out = np.empty((len(body), 3))
    k = 0
    for number, ln in enumerate(lines, 1):
        if not ln.startswith(b"v "):
            continue
        try:
            out[k] = [float(t) for t in ln.split()[1:4]]
            if len(ln.split()) < 4:
                raise ValueError
        except ValueError:
            raise InputError(f"{path}:{number}: bad vertex line {ln.decode(errors='replace')!r}") from None
        k += 1
    return out


def _obj_faces(lines, path: Path, n_vertices: int) -> np.ndarray:
    """(T, 3) int, 0-based, from the ``f`` lines of an OBJ; polygons are split into fans."""
    body = [ln[2:] for ln in lines if ln.startswith(b"f ")]
    if body and b"/" not in body[0] and b"-" not in body[0]:
        flat = _numbers(body, np.int64)
        if len(flat) == 3 * len(body):
            return flat.reshape(-1, 3) - 1
    tris = []
    for number, ln in enumerate(lines, 1):
        if not ln.startswith(b"f "):
            continue
        try:
            idx = [int(t.split(b"/")[0]) for t in ln.split()[1:]]
            if len(idx) < 3 or 0 in idx:
                raise ValueError
        except ValueError:
            raise InputError(f"{path}:{number}: bad face line {ln.decode(errors='replace')!r}") from None
        idx = [i - 1 if i > 0 else n_vertices + i for i in idx]
        tris.extend((idx[0], idx[j], idx[j + 1]) for j in range(1, len(idx) - 1))
    return np.array(tris, dtype=np.int64).reshape(-1, 3)


def read_obj(path):
    """Read one OBJ mesh.

    Returns
    -------
    vertices : (V, 3) float
    faces : (T, 3) int, 0-based
    """
    path = Path(path)
    lines = _read_bytes(path).splitlines()
    vertices = _obj_vertices(lines, path)
    faces = _obj_faces(lines, path, len(vertices))
    if len(vertices) == 0 or len(faces) == 0:
        raise InputError(f"{path}: no {'vertices' if len(vertices) == 0 else 'faces'} in OBJ file")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise InputError(f"{path}: a face refers to a vertex outside 1..{len(vertices)}")
    return vertices, faces


def write_obj(path, vertices: np.ndarray, faces: np.ndarray):
    """Write a triangle mesh, (V, 3) float vertices and (T, 3) int 0-based faces, as OBJ (atomically)."""
    with atomic_output(path) as tmp, open(tmp, "w") as fh:
        np.savetxt(fh, vertices, fmt="v %.7g %.7g %.7g")
        np.savetxt(fh, np.asarray(faces) + 1, fmt="f %d %d %d")


def read_obj_sequence(folder, fps: float = 24.0, progress=None) -> MeshAnimation:
    """Read a folder of OBJ files, one per frame, in natural order (``2.obj`` before ``10.obj``).

    Every frame must have the connectivity of the first; the animation is named after the folder.
    ``progress(fraction)``, optional, is told the share of the frames read after each.
    """
    report = progress or (lambda fraction: None)
    folder = Path(folder)
    files = sorted((p for p in folder.iterdir() if p.suffix.lower() == ".obj"), key=_natural_key)
    if len(files) < 2:
        raise InputError(f"{folder}: needs at least 2 OBJ frames, found {len(files)}")
    vertices, faces = read_obj(files[0])
    face_text = [ln for ln in _read_bytes(files[0]).splitlines() if ln.startswith(b"f ")]
    positions = np.empty((len(files), len(vertices), 3))
    positions[0] = vertices
    report(1 / len(files))
    for i, path in enumerate(files[1:], 1):
        lines = _read_bytes(path).splitlines()
        v = _obj_vertices(lines, path)
        if len(v) != len(vertices):
            raise InputError(f"{path}: frame {i} has {len(v)} vertices, the first frame {files[0].name} has {len(vertices)}")
        if [ln for ln in lines if ln.startswith(b"f ")] != face_text:
            if not np.array_equal(_obj_faces(lines, path, len(v)), faces):
                raise InputError(f"{path}: frame {i} has other faces than the first frame {files[0].name}")
        positions[i] = v
        report((i + 1) / len(files))
    return MeshAnimation(faces, positions, name=folder.name, fps=fps)


# ----------------------------------------------------------------------------- npz

def read_arrays(path, kind: str, required=()) -> dict:
    """Every array of an ``.npz`` archive by name; InputError naming the file if it is unreadable.

    ``kind`` says what the file should be (e.g. "segmentation"), for the messages; arrays
    named in ``required`` must be there.
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: data[name] for name in data.files}
    except Exception as e:  # a missing file, or numpy's several errors for corrupt archives
        raise InputError(f"{path}: not a readable {kind} .npz ({e})") from None
    missing = [name for name in required if name not in arrays]
    if missing:
        raise InputError(f"{path}: missing array(s) {', '.join(missing)} (not a {kind} file)")
    return arrays


def read_segmentation(path, anim: MeshAnimation) -> np.ndarray:
    """The ``face_labels`` (T,) int of a segmentation ``.npz`` (arrays ``face_labels``, ``k``), checked against ``anim``.

    InputError when the file is unreadable, lacks either array, has another triangle count
    than ``anim``, or labels outside 0..k-1.
    """
    data = read_arrays(path, "segmentation", ("face_labels", "k"))
    labels, k = data["face_labels"], data["k"]
    if labels.shape != (anim.n_faces,) or not np.issubdtype(labels.dtype, np.integer):
        raise InputError(f"{path}: face_labels has shape {labels.shape} ({labels.dtype}), "
                         f"but {anim.name} has {anim.n_faces} triangles (integer labels needed)")
    if k.shape != () or not np.issubdtype(k.dtype, np.integer):
        raise InputError(f"{path}: k must be one integer, got {k.dtype} {k.shape}")
    if labels.min() < 0 or labels.max() >= k:
        raise InputError(f"{path}: face_labels outside 0..k-1 (k = {int(k)})")
    return labels


def read_npz(path) -> MeshAnimation:
    """Read an animation saved by :func:`write_npz` (arrays ``positions``, ``faces``; optional ``name``, ``fps``)."""
    data = read_arrays(path, "animation", ("faces", "positions"))
    name = str(data["name"]) if "name" in data else Path(path).stem
    fps = float(data["fps"]) if "fps" in data else 24.0
    return MeshAnimation(data["faces"], data["positions"], name=name, fps=fps)


def write_npz(path, anim: MeshAnimation):
    """Save an animation as ``.npz`` (positions float32 (N,V,3), faces int32 (T,3), name, fps)."""
    with atomic_output(path) as tmp:
        np.savez_compressed(tmp, positions=anim.positions.astype(np.float32),
                            faces=anim.faces.astype(np.int32), name=anim.name, fps=anim.fps)


# ----------------------------------------------------------------------------- point caches

def _with_base(path: Path, base, positions: np.ndarray, fps: float, frame_start: int = 1) -> MeshAnimation:
    if base is None:
        raise InputError(f"{path}: a point cache holds no faces; give the base mesh (--base MESH.obj)")
    vertices, faces = read_obj(base)
    if positions.shape[1] != len(vertices):
        raise InputError(f"{path}: cache has {positions.shape[1]} points, base mesh {base} has {len(vertices)} vertices")
    return MeshAnimation(faces, positions, name=path.stem, fps=fps, frame_start=frame_start)


def read_pc2(path, base, fps: float = 24.0) -> MeshAnimation:
    """Read a ``.pc2`` point cache (little-endian, POINTCACHE2) with faces from the base OBJ ``base``.

    The header's start frame and sample rate (scene frames between samples) are kept: sample i
    plays on scene frame ``start + i`` at ``fps / rate`` samples per second, so the samples
    keep their times in seconds (at ``fps`` scene frames per second) and the first its frame.
    """
    path = Path(path)
    data = _read_bytes(path)
    if len(data) < _PC2_HEADER.itemsize or not data.startswith(_PC2_MAGIC):
        raise InputError(f"{path}: not a PC2 point cache (missing POINTCACHE2 header)")
    head = np.frombuffer(data, _PC2_HEADER, count=1)[0]
    n, v = int(head["samples"]), int(head["points"])
    body = np.frombuffer(data, "<f4", offset=_PC2_HEADER.itemsize)
    if n < 0 or v <= 0 or body.size != n * v * 3:
        raise InputError(f"{path}: header says {n} frames × {v} points, file holds {body.size // 3} points")
    start, rate = float(head["start"]), float(head["rate"])
    if not (np.isfinite(start) and np.isfinite(rate) and rate > 0):
        raise InputError(f"{path}: header has start frame {start:g} and sample rate {rate:g} (a positive rate needed)")
    return _with_base(path, base, body.reshape(n, v, 3).astype(np.float64), fps / rate, round(start))


def write_pc2(path, anim: MeshAnimation):
    """Write the positions of ``anim`` as a ``.pc2`` point cache (its start frame, one sample per frame)."""
    head = np.array([(_PC2_MAGIC, 1, anim.n_vertices, anim.frame_start, 1.0, anim.n_frames)], _PC2_HEADER)
    with atomic_output(path) as tmp, open(tmp, "wb") as fh:
        fh.write(head.tobytes())
        fh.write(anim.positions.astype("<f4").tobytes())


def read_mdd(path, base, fps: float = 24.0) -> MeshAnimation:
    """Read an ``.mdd`` point cache (big-endian: frames, points, times, positions) with faces from ``base``.

    Blender's MDD exporter writes a rest frame (the undeformed mesh) after the times, one block of
    positions more than the header's frame count; other tools write none. Both are read, and the
    rest frame, which is not a frame of the animation, is dropped.
    """
    path = Path(path)
    data = _read_bytes(path)
    if len(data) < 8:
        raise InputError(f"{path}: too short for an MDD header")
    n, v = (int(x) for x in np.frombuffer(data, ">i4", count=2))
    expected = 8 + 4 * n + 12 * n * v
    rest = 12 * v if n > 0 and v > 0 and len(data) == expected + 12 * v else 0  # Blender's rest frame
    if n <= 0 or v <= 0 or len(data) != expected + rest:
        raise InputError(f"{path}: header says {n} frames × {v} points ({expected} bytes, or {expected + 12 * v} "
                         f"with a rest frame), file has {len(data)} bytes")
    positions = np.frombuffer(data, ">f4", offset=8 + 4 * n + rest).reshape(n, v, 3).astype(np.float64)
    return _with_base(path, base, positions, fps)


def load_animation(path, base=None, fps: float = 24.0) -> MeshAnimation:
    """Read an animation from a folder of OBJ frames, a ``.npz``, or a ``.pc2``/``.mdd`` cache with ``base``."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file or folder")
    if path.is_dir():
        return read_obj_sequence(path, fps=fps)
    suffix = path.suffix.lower()
    if suffix == ".npz":
        return read_npz(path)
    if suffix == ".pc2":
        return read_pc2(path, base, fps=fps)
    if suffix == ".mdd":
        return read_mdd(path, base, fps=fps)
    if suffix in SCENE_FILES:
        raise InputError(f"{path}: a scene file is read by bake, through Blender's importers "
                         "(info, segment, cells and collage take an OBJ folder, .npz, .pc2 or .mdd)")
    raise InputError(f"{path}: unknown animation format {suffix!r} (use an OBJ folder, .npz, .pc2 or .mdd, "
                     f"or with bake a scene file: {', '.join(SCENE_FILES)})")
