"""UV-mapped meshes built in code, with known seams: tests, the demo dataset, benchmarks.

Each constructor returns a welded `Mesh` whose UV layout is what an artist would make, and
`expected_seams(name, **params)` gives its seam-edge and island counts computed independently
of the seam extractor (from the construction, not from the mesh).
"""

from __future__ import annotations

import numpy as np

from seamgpt.seam_extract.geometry import triangle_normals
from seamgpt.seam_extract.mesh import Mesh
from seamgpt.seam_extract.weld import weld_mesh


def _grid_patch(pos: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triangulate a (R, C) grid: pos (R, C, 3), uv (R, C, 2) -> (positions, faces, corner_uv)."""
    r, c = pos.shape[:2]
    idx = np.arange(r * c).reshape(r, c)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    d, e = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, e], 1), np.stack([a, e, d], 1)])
    flat_uv = uv.reshape(-1, 2)
    return pos.reshape(-1, 3), faces, flat_uv[faces]


def _assemble(patches, name: str, outward_from: np.ndarray | None = None) -> Mesh:
    positions, faces, corner_uv, offset = [], [], [], 0
    for p, f, uv in patches:
        positions.append(p)
        faces.append(f + offset)
        corner_uv.append(uv)
        offset += len(p)
    p = np.concatenate(positions)
    f = np.concatenate(faces)
    uv = np.concatenate(corner_uv).astype(np.float32)
    if outward_from is not None:
        # orient every face away from the given centre (per face, for closed convex-ish shapes)
        tri = p[f]
        n = triangle_normals(tri)
        inward = np.einsum("ij,ij->i", n, tri.mean(1) - outward_from) < 0
        f[inward] = f[inward][:, ::-1]
        uv[inward] = uv[inward][:, ::-1]
    return weld_mesh(p, f, uv, weld_tol=1e-9, source=f"procedural:{name}")


def uv_cube(n: int = 2, size: float = 1.0) -> Mesh:
    """A cube of (n x n)-quad faces with a cross-shaped net (one island, 7n seam edges).

    Net (in quarter units):   . T . .
                              L F R B
                              . D . .
    joined edges F-T, F-L, F-R, F-D, R-B; the other 7 cube edges are seams.
    """
    if n < 1:
        raise ValueError("n must be >= 1")
    s = np.linspace(0.0, 1.0, n + 1)
    a, b = np.meshgrid(s, s, indexing="ij")  # a, b in [0, 1]
    one, zero = np.ones_like(a), np.zeros_like(a)
    # (3D grid as (x, y, z), net coordinates (u, v)) per face, unit cube [0,1]^3
    faces = {
        "F": ((a, b, one), (1 + a, 1 + b)),
        "T": ((a, one, b), (1 + a, 3 - b)),
        "D": ((a, zero, b), (1 + a, b)),
        "L": ((zero, b, a), (a, 1 + b)),
        "R": ((one, b, a), (3 - a, 1 + b)),
        "B": ((a, b, zero), (4 - a, 1 + b)),
    }
    patches = []
    for (x, y, z), (u, v) in faces.values():
        pos = (np.stack([x, y, z], -1) - 0.5) * size
        patches.append(_grid_patch(pos, np.stack([u, v], -1) / 4.0))
    return _assemble(patches, f"cube(n={n})", outward_from=np.zeros(3))


def uv_cylinder(n_around: int = 16, n_height: int = 4, radius: float = 0.5, height: float = 1.0,
                seam_angle: float = 0.0) -> Mesh:
    """A capped cylinder: the side cut along one vertical line (at `seam_angle` about y, radians
    from +x towards +z), each cap its own island.

    3 islands; seam edges = n_height (the cut) + 2 * n_around (the cap rims).
    """
    if n_around < 3 or n_height < 1:
        raise ValueError("need n_around >= 3 and n_height >= 1")
    t = np.linspace(0.0, 1.0, n_around + 1)  # last column duplicates the first in 3D
    h = np.linspace(0.0, 1.0, n_height + 1)
    tt, hh = np.meshgrid(t, h, indexing="ij")
    ang = 2 * np.pi * tt + seam_angle
    side = np.stack([radius * np.cos(ang), (hh - 0.5) * height, radius * np.sin(ang)], -1)
    patches = [_grid_patch(side, np.stack([tt * 0.6, hh * 0.6], -1))]
    ring = 2 * np.pi * np.arange(n_around) / n_around + seam_angle
    for y, u0 in ((-0.5 * height, 0.65), (0.5 * height, 0.65)):
        rim = np.stack([radius * np.cos(ring), np.full(n_around, y), radius * np.sin(ring)], -1)
        pos = np.concatenate([rim, [[0.0, y, 0.0]]])
        uv = np.concatenate([np.stack([np.cos(ring), np.sin(ring)], -1), [[0.0, 0.0]]]) * 0.15
        uv = uv + np.array([u0 + 0.15, 0.15 if y < 0 else 0.5])
        centre = n_around
        f = np.stack([np.full(n_around, centre), np.arange(n_around), (np.arange(n_around) + 1) % n_around], 1)
        patches.append((pos, f, uv[f]))
    return _assemble(patches, f"cylinder({n_around},{n_height})", outward_from=np.zeros(3))


def uv_sphere(n_lon: int = 16, n_lat: int = 8, radius: float = 0.5) -> Mesh:
    """A UV sphere (equirectangular), cut along one meridian; poles share one UV each.

    1 island; seam edges = n_lat (the meridian from pole to pole).
    """
    if n_lon < 3 or n_lat < 2:
        raise ValueError("need n_lon >= 3 and n_lat >= 2")
    lon = np.linspace(0.0, 1.0, n_lon + 1)
    lat = np.linspace(0.0, 1.0, n_lat + 1)[1:-1]  # rings without the poles
    uu, vv = np.meshgrid(lon, lat, indexing="ij")
    th, ph = 2 * np.pi * uu, np.pi * vv
    pos = np.stack([radius * np.sin(ph) * np.cos(th), -radius * np.cos(ph), radius * np.sin(ph) * np.sin(th)], -1)
    patches = []
    if n_lat > 2:
        patches.append(_grid_patch(pos, np.stack([uu, vv], -1)))
    for ring, pole_y, pole_v in ((0, -radius, 0.0), (len(lat) - 1, radius, 1.0)):
        rp, ruv = pos[:, ring], np.stack([uu[:, ring], vv[:, ring]], -1)
        p = np.concatenate([rp, [[0.0, pole_y, 0.0]]])
        uv = np.concatenate([ruv, [[0.5, pole_v]]])
        k = np.arange(n_lon)
        f = np.stack([np.full(n_lon, n_lon + 1), k, k + 1], 1)
        patches.append((p, f, uv[f]))
    return _assemble(patches, f"sphere({n_lon},{n_lat})", outward_from=np.zeros(3))


def uv_torus(n_major: int = 16, n_minor: int = 8, major: float = 0.35, minor: float = 0.15,
             theta0: float = 0.0, phi0: float = 0.0) -> Mesh:
    """A torus with its standard (theta, phi) UVs: 1 island, seams along one meridian loop (at
    angle theta0 around the ring) and one longitude loop (at angle phi0 around the tube; pi puts
    it on the inner side, where an artist hides it): n_major + n_minor seam edges."""
    if n_major < 3 or n_minor < 3:
        raise ValueError("need n_major >= 3 and n_minor >= 3")
    u = np.linspace(0.0, 1.0, n_major + 1)
    v = np.linspace(0.0, 1.0, n_minor + 1)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    th, ph = 2 * np.pi * uu + theta0, 2 * np.pi * vv + phi0
    r = major + minor * np.cos(ph)
    pos = np.stack([r * np.cos(th), minor * np.sin(ph), r * np.sin(th)], -1)
    p, f, uv = _grid_patch(pos, np.stack([uu, vv], -1))
    # orient outward from the tube's core circle
    tri = p[f]
    c = tri.mean(1)
    core = c.copy()
    core[:, 1] = 0
    core[:, [0, 2]] *= major / np.linalg.norm(c[:, [0, 2]], axis=1, keepdims=True)
    n = triangle_normals(tri)
    inward = np.einsum("ij,ij->i", n, c - core) < 0
    f[inward] = f[inward][:, ::-1]
    uv[inward] = uv[inward][:, ::-1]
    return weld_mesh(p, f, uv.astype(np.float32), weld_tol=1e-9, source=f"procedural:torus({n_major},{n_minor})")


def _rot(axis: str, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    if axis == "x":
        return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def combine(parts: list[tuple[Mesh, np.ndarray, np.ndarray]], name: str) -> Mesh:
    """One mesh of several parts, each (mesh, rotation (3, 3), offset (3,)); parts stay separate
    components (no vertex is shared), so their islands and seams simply add up."""
    pos, faces, uv, offset = [], [], [], 0
    for m, rot, t in parts:
        pos.append(m.vertices @ np.asarray(rot).T + np.asarray(t))
        faces.append(m.faces + offset)
        uv.append(m.corner_uv)
        offset += m.n_vertices
    return weld_mesh(np.concatenate(pos), np.concatenate(faces), np.concatenate(uv).astype(np.float32),
                     weld_tol=1e-9, source=f"procedural:{name}")


def uv_mug(n_around: int = 24, n_height: int = 6, n_handle: int = 16, n_tube: int = 8,
           radius: float = 0.4, height: float = 1.0) -> Mesh:
    """A mug: a capped cylinder body whose vertical cut runs down the back (the side facing -x,
    away from the handle) and a torus handle on the +x side, cut around the tube where it enters
    the body and along its inner side (hidden). 4 islands (body side, two caps, handle)."""
    body = uv_cylinder(n_around, n_height, radius, height, seam_angle=np.pi)
    major, minor = 0.28 * height, 0.05 * height
    # the handle's ring in the xy plane (torus built in xz: rotate about x), the meridian cut at
    # theta = pi (inside the body wall), the longitude cut on the inner side of the tube
    handle = uv_torus(n_handle, n_tube, major, minor, theta0=np.pi, phi0=np.pi)
    return combine([(body, np.eye(3), np.zeros(3)),
                    (handle, _rot("x", np.pi / 2), np.array([radius + 0.6 * major, 0.0, 0.0]))],
                   f"mug({n_around},{n_height},{n_handle},{n_tube})")


def uv_figure(n_around: int = 12, n_height: int = 4, n_lon: int = 14, n_lat: int = 8,
              limb_length: float = 0.6, limb_radius: float = 0.09) -> Mesh:
    """A figure: a capped-cylinder torso, a UV-sphere head cut down the back, and four capped
    cylinder limbs (arms along x, legs along -y), each cut around where it joins the torso (its
    cap rim) and along its back / inner side. 1 (head) + 3 * 5 (torso, limbs) = 16 islands."""
    torso_r, torso_h = 0.3, 0.8
    parts = [(uv_cylinder(n_around, n_height, torso_r, torso_h, seam_angle=-np.pi / 2), np.eye(3), np.zeros(3))]
    # the sphere's meridian cut is at longitude 0 (+x): turn it to face -z (the back)
    parts.append((uv_sphere(n_lon, n_lat, 0.22), _rot("y", np.pi / 2), np.array([0.0, torso_h / 2 + 0.24, 0.0])))
    limb = uv_cylinder(max(6, n_around // 2), n_height, limb_radius, limb_length, seam_angle=-np.pi / 2)
    for side in (-1.0, 1.0):
        # arms: the cylinder's axis (y) turned onto x; its cut (at -z) stays at the back
        parts.append((limb, _rot("z", side * np.pi / 2),
                      np.array([side * (torso_r + limb_length / 2), torso_h / 2 - 1.5 * limb_radius, 0.0])))
        # legs: hang below the torso, the cut on the inner side (facing the other leg)
        parts.append((limb, _rot("y", -side * np.pi / 2),
                      np.array([side * 0.13, -torso_h / 2 - limb_length / 2, 0.0])))
    return combine(parts, f"figure({n_around},{n_height},{n_lon},{n_lat})")


PROCEDURAL = {"cube": uv_cube, "cylinder": uv_cylinder, "sphere": uv_sphere, "torus": uv_torus}
# several components each, in arrangements training never builds: the generalisation set's own shapes
HELD_OUT = {"mug": uv_mug, "figure": uv_figure}


def generalisation_set(n: int = 12, seed: int = 1009) -> list[tuple[str, Mesh, int]]:
    """The held-out evaluation set of issue 9 item 4: shapes and parameters training never sees.
    Training data are cubes, cylinders, spheres and tori (`seamgpt data build
    manifests/demo.toml`: cylinders 8-48 around x 1-16 high or 80-120 x 30-45, tori 8-64 x 4-24
    or 80-120 x 30-45; `--data procedural`: 8-20), 40% of the demo build's with 1-4 smaller
    coarse ones stuck on at random poses (`pipeline.demo._assembly`: parts 6-16 around, placed
    and turned at random; a small torus on a cylinder can come near a mug's handle, but nothing
    builds the handle or limb arrangements below). Here: mugs and figures (several components,
    artist-like cuts around handles and limbs and along hidden sides), cylinders of 52-60 x 17-20
    and tori of 66-70 x 25-29 with their cuts turned to the back; seeds [seed, 9] (training uses
    [0, i], [0, i, 11] and [seed, i, 7]). Returns (name, mesh, construction islands)."""
    rng = np.random.default_rng([seed, 9])
    out = []
    for i in range(n):
        kind = ("mug", "figure", "cylinder", "torus")[i % 4]
        if kind == "mug":
            m = uv_mug(int(rng.integers(22, 33)), int(rng.integers(4, 9)), int(rng.integers(12, 21)),
                       int(rng.integers(6, 11)), radius=float(rng.uniform(0.3, 0.5)))
            islands = 4
        elif kind == "figure":
            m = uv_figure(int(rng.integers(10, 17)), int(rng.integers(3, 6)), int(rng.integers(10, 17)),
                          int(rng.integers(6, 10)), limb_length=float(rng.uniform(0.45, 0.75)))
            islands = 16
        elif kind == "cylinder":
            m = uv_cylinder(int(rng.integers(52, 61)), int(rng.integers(17, 21)), radius=float(rng.uniform(0.2, 0.6)),
                            seam_angle=float(rng.uniform(0.6, 0.9) * np.pi))
            islands = 3
        else:
            m = uv_torus(int(rng.integers(66, 71)), int(rng.integers(25, 30)), theta0=float(rng.uniform(0.5, 1.5) * np.pi),
                         phi0=np.pi)
            islands = 1
        out.append((f"gen_{i:02d}_{kind}", m, islands))
    return out


def expected_seams(name: str, **params) -> dict:
    """Seam-edge, island and vertex counts of a procedural mesh, from its construction."""
    if name == "cube":
        n = params.get("n", 2)
        return {"seam_edges": 7 * n, "islands": 1, "vertices": 6 * n * n + 2, "faces": 12 * n * n}
    if name == "cylinder":
        a, h = params.get("n_around", 16), params.get("n_height", 4)
        return {"seam_edges": h + 2 * a, "islands": 3, "vertices": a * (h + 1) + 2, "faces": 2 * a * h + 2 * a}
    if name == "sphere":
        lo, la = params.get("n_lon", 16), params.get("n_lat", 8)
        return {"seam_edges": la, "islands": 1, "vertices": lo * (la - 1) + 2, "faces": 2 * lo * (la - 2) + 2 * lo}
    if name == "torus":
        ma, mi = params.get("n_major", 16), params.get("n_minor", 8)
        return {"seam_edges": ma + mi, "islands": 1, "vertices": ma * mi, "faces": 2 * ma * mi}
    raise KeyError(f"unknown procedural mesh {name!r}; choose from {sorted(PROCEDURAL)}")
