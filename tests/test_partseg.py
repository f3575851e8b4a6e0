"""Seam-guided part segmentation: patch majority vote over PartField-style labels."""

import numpy as np
import pytest

from seamgpt.infer.partseg import load_labels, patch_majority, seam_patches
from seamgpt.cli import main
from seamgpt.seam_extract.procedural import uv_cylinder
from seamgpt.seam_extract.seams import seam_edge_mask, uv_islands


def _noisy_labels(patch, seed=0, noise=0.3):
    """Non-contiguous label per patch, with a minority of faces relabelled at random."""
    rng = np.random.default_rng(seed)
    values = rng.choice(np.arange(1000), size=int(patch.max()) + 1, replace=False) * 7 + 3
    labels = values[patch]
    for p in range(int(patch.max()) + 1):
        faces = np.flatnonzero(patch == p)
        k = int(noise * len(faces))
        flip = rng.choice(faces, size=k, replace=False)
        labels[flip] = rng.choice(values, size=k)
    return labels, values


@pytest.mark.parametrize("seed", range(3))
def test_majority_recovers_patch_labels(seed):
    m = uv_cylinder(24, 6)
    patch = seam_patches(m, seam_edge_mask(m))
    assert np.array_equal(patch, uv_islands(m))  # patches are the UV islands
    labels, values = _noisy_labels(patch, seed)
    out = patch_majority(patch, labels)
    assert np.array_equal(out, values[patch])
    # constant on each patch, and every output label was an input label
    for p in np.unique(patch):
        assert len(np.unique(out[patch == p])) == 1
    assert set(np.unique(out)) <= set(np.unique(labels))


def test_majority_is_idempotent_and_ties_go_low():
    patch = np.array([0, 0, 1, 1, 1])
    labels = np.array([9, 4, 2, 2, 8])
    out = patch_majority(patch, labels)
    assert out.tolist() == [4, 4, 2, 2, 2]
    assert np.array_equal(patch_majority(patch, out), out)


def test_load_labels_formats(tmp_path):
    lab = np.array([5, 5, 12, 40])
    np.save(tmp_path / "a.npy", lab)
    np.save(tmp_path / "b.npy", lab[:, None])
    np.save(tmp_path / "f.npy", lab.astype(np.float32))
    (tmp_path / "c.txt").write_text("\n".join(map(str, lab)) + "\n")
    for name in ("a.npy", "b.npy", "f.npy", "c.txt"):
        assert np.array_equal(load_labels(tmp_path / name, 4), lab)
    with pytest.raises(ValueError, match="4 labels for a mesh of 5 faces"):
        load_labels(tmp_path / "a.npy", 5)
    np.save(tmp_path / "bad.npy", np.array([0.5, 1, 2, 3]))
    with pytest.raises(ValueError, match="integers"):
        load_labels(tmp_path / "bad.npy", 4)
    np.save(tmp_path / "obj.npy", np.array([{"a": 1}] * 4, dtype=object), allow_pickle=True)
    with pytest.raises(ValueError, match="obj.npy"):
        load_labels(tmp_path / "obj.npy", 4)
    np.save(tmp_path / "3d.npy", np.zeros((4, 2), np.int64))
    with pytest.raises(ValueError, match="shape"):
        load_labels(tmp_path / "3d.npy", 4)


def test_partseg_cli(tmp_path, capsys):
    from test_infer_cli import write_obj_with_uv

    m = uv_cylinder(24, 6)
    src = tmp_path / "cyl.obj"
    write_obj_with_uv(src, m)
    from seamgpt.seam_extract.io import load_mesh

    mesh = load_mesh(src)
    patch = uv_islands(mesh)
    labels, values = _noisy_labels(patch, 1)
    np.save(tmp_path / "labels.npy", labels[:, None])
    out = tmp_path / "parts.ply"
    assert main(["partseg", str(src), "--labels", str(tmp_path / "labels.npy"), "--seams", "artist", "-o", str(out)]) == 0
    got = np.load(tmp_path / "parts.ply.labels.npy")  # named after the whole output name: .ply and .glb never collide
    assert np.array_equal(got, values[patch])
    import trimesh

    tm = trimesh.load(out, process=False)
    assert len(tm.faces) == mesh.n_faces
    assert len(np.unique(np.asarray(tm.visual.vertex_colors)[:, :3], axis=0)) == len(np.unique(got))
    np.save(tmp_path / "short.npy", labels[:-1])
    assert main(["partseg", str(src), "--labels", str(tmp_path / "short.npy"), "-o", str(out)]) == 2
    assert "short.npy" in capsys.readouterr().err


@pytest.mark.shared
def test_partseg_on_spot_patches_are_its_13_islands(shared_meshes):
    from seamgpt.seam_extract.io import load_mesh
    from seamgpt.infer.sources import seams_for

    m = load_mesh(shared_meshes / "fam" / "common3d" / "spot.obj")
    patch = seam_patches(m, seams_for(m, "artist").cut)
    assert int(patch.max()) + 1 == 13
    labels, values = _noisy_labels(patch, 2, noise=0.25)
    assert np.array_equal(patch_majority(patch, labels), values[patch])
