"""Coarser copies of COLLADA (.dae) visual meshes, for self-contained replays of bounded size.

A Meshcat replay embeds every mesh file it shows; Baxter's 15 visual DAE files of example-robot-data
weigh 24 MB (35 MB once base64-encoded in the HTML), far more than the motion they are shown for.
:func:`simplify_dae` keeps the file's structure (scene nodes and their transforms, up axis, units,
materials) and replaces only the triangle data of each geometry: vertices are merged by vertex
clustering on a grid (cell = ``cell_fraction`` of the geometry's bounding-box diagonal), triangles
that collapse are dropped, and normals become one per triangle (flat shading). Texture coordinates
are dropped (the Baxter meshes use material colours only).
"""

from __future__ import annotations

import hashlib
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from robust_dexterity.models.checks import check_range

_NS = "http://www.collada.org/2005/11/COLLADASchema"
_Q = f"{{{_NS}}}"


def _floats(source) -> np.ndarray:
    return np.array(source.find(f"{_Q}float_array").text.split(), dtype=float)


def _format(values: np.ndarray) -> str:
    return " ".join(f"{v:.5g}" for v in np.asarray(values).ravel())


def _triangles(prim, n_inputs: int) -> np.ndarray:
    """(T, 3, n_inputs) index triples of a <triangles> or <polylist> (fan-triangulated)."""
    p = np.array(prim.find(f"{_Q}p").text.split(), dtype=np.int64).reshape(-1, n_inputs)
    if prim.tag == f"{_Q}triangles":
        return p.reshape(-1, 3, n_inputs)
    counts = np.array(prim.find(f"{_Q}vcount").text.split(), dtype=np.int64)
    tris, start = [], 0
    for count in counts:
        for k in range(1, count - 1):
            tris.append(p[[start, start + k, start + k + 1]])
        start += count
    return np.array(tris).reshape(-1, 3, n_inputs)


def _simplify_mesh(mesh, cell_fraction: float) -> None:
    vertices = mesh.find(f"{_Q}vertices")
    position_id = next(
        i.get("source")[1:]
        for i in vertices.findall(f"{_Q}input")
        if i.get("semantic") == "POSITION"
    )
    sources = {s.get("id"): s for s in mesh.findall(f"{_Q}source")}
    points = _floats(sources[position_id]).reshape(-1, 3)
    prims = [p for p in mesh if p.tag in (f"{_Q}triangles", f"{_Q}polylist")]
    if not prims or len(points) == 0:
        return
    cell = cell_fraction * float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)) or 1.0)
    keys = np.floor((points - points.min(axis=0)) / cell).astype(np.int64)
    _, cluster, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    cluster = cluster.ravel()
    merged = np.zeros((counts.size, 3))
    np.add.at(merged, cluster, points)
    merged /= counts[:, None]

    faces_by_prim = []
    for prim in prims:
        inputs = prim.findall(f"{_Q}input")
        n_inputs = max(int(i.get("offset")) for i in inputs) + 1
        vertex_offset = next(int(i.get("offset")) for i in inputs if i.get("semantic") == "VERTEX")
        tris = cluster[_triangles(prim, n_inputs)[:, :, vertex_offset]]
        keep = (tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2]) & (tris[:, 0] != tris[:, 2])
        tris = np.unique(tris[keep], axis=0) if keep.any() else tris[:0]
        faces_by_prim.append(tris)
    faces = np.concatenate(faces_by_prim) if faces_by_prim else np.zeros((0, 3), np.int64)
    a, b, c = merged[faces[:, 0]], merged[faces[:, 1]], merged[faces[:, 2]]
    normals = np.cross(b - a, c - a)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)

    for source in list(sources.values()):
        mesh.remove(source)
    for name, data in (("positions", merged), ("normals", normals)):
        source = ET.Element(f"{_Q}source", id=f"{position_id}-{name}")
        array = ET.SubElement(
            source, f"{_Q}float_array", id=f"{position_id}-{name}-array", count=str(data.size)
        )
        array.text = _format(data)
        technique = ET.SubElement(source, f"{_Q}technique_common")
        accessor = ET.SubElement(
            technique,
            f"{_Q}accessor",
            source=f"#{position_id}-{name}-array",
            count=str(len(data)),
            stride="3",
        )
        for axis in "XYZ":
            ET.SubElement(accessor, f"{_Q}param", name=axis, type="float")
        mesh.insert(0 if name == "positions" else 1, source)
    vertices.find(f"{_Q}input").set("source", f"#{position_id}-positions")
    for extra in vertices.findall(f"{_Q}input")[1:]:
        vertices.remove(extra)

    first_face = 0
    for prim, tris in zip(prims, faces_by_prim, strict=True):
        index = list(mesh).index(prim)
        material = prim.get("material")
        mesh.remove(prim)
        new = ET.Element(f"{_Q}triangles", count=str(len(tris)))
        if material is not None:
            new.set("material", material)
        ET.SubElement(
            new, f"{_Q}input", semantic="VERTEX", source=f"#{vertices.get('id')}", offset="0"
        )
        ET.SubElement(
            new, f"{_Q}input", semantic="NORMAL", source=f"#{position_id}-normals", offset="1"
        )
        face_ids = np.arange(first_face, first_face + len(tris))
        first_face += len(tris)
        pairs = np.stack([tris, np.repeat(face_ids[:, None], 3, axis=1)], axis=2)
        ET.SubElement(new, f"{_Q}p").text = " ".join(map(str, pairs.ravel()))
        mesh.insert(index, new)


def simplify_dae(text: str, cell_fraction: float = 0.01) -> str:
    """The DAE document ``text`` with every mesh simplified (see the module docstring)."""
    check_range("cell_fraction", cell_fraction, 0.0, 1.0, open_low=True, open_high=True)
    ET.register_namespace("", _NS)
    root = ET.fromstring(text)
    for mesh in root.iter(f"{_Q}mesh"):
        _simplify_mesh(mesh, cell_fraction)
    return ET.tostring(root, encoding="unicode")


def simplified_copy(path: Path, cell_fraction: float = 0.025) -> Path:
    """A simplified copy of the DAE at ``path``, cached in the temp folder by content hash."""
    data = Path(path).read_bytes()
    digest = hashlib.sha256(data + repr(cell_fraction).encode()).hexdigest()[:16]
    out = Path(tempfile.gettempdir(), "robust_dexterity_meshes", f"{Path(path).stem}_{digest}.dae")
    if not out.is_file():
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(".tmp")
        tmp.write_text(simplify_dae(data.decode("utf-8", errors="replace"), cell_fraction))
        tmp.replace(out)
    return out
