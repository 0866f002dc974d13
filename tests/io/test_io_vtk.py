"""Tests for model.io.vtk: .vtu writers (read back with meshio) and .pvd collections."""

import os
import xml.etree.ElementTree as ET

import meshio
import numpy as np
import pytest

from model.geometry import box, cylinder
from model.io import PvdCollection, write_bonds, write_mesh, write_particles


@pytest.fixture
def rng():
    return np.random.default_rng(123)


def cell_block(m, kind):
    blocks = [c for c in m.cells if c.type == kind]
    assert len(blocks) == 1 and len(m.cells) == 1
    return blocks[0].data


def test_particles_roundtrip_exact(tmp_path, rng):
    n = 50
    x = rng.normal(size=(n, 3))
    r = rng.uniform(1e-4, 1e-3, n)
    data = {
        "velocity_m_s": rng.normal(size=(n, 3)),
        "mass_kg": rng.uniform(size=n).astype(np.float32),
        "id": np.arange(n, dtype=np.int64) * 7,
        "fragment": rng.integers(0, 5, n).astype(np.int32),
    }
    p = write_particles(tmp_path / "p.vtu", x, r, data)
    m = meshio.read(p)
    np.testing.assert_array_equal(m.points, x)
    np.testing.assert_array_equal(cell_block(m, "vertex").ravel(), np.arange(n))
    np.testing.assert_array_equal(m.point_data["radius_m"], r)
    for k, v in data.items():
        assert m.point_data[k].dtype == v.dtype, k
        np.testing.assert_array_equal(m.point_data[k], v)
    # binary XML, zlib-compressed, as ParaView expects
    root = ET.parse(p).getroot()
    assert root.get("type") == "UnstructuredGrid"
    assert root.get("compressor") == "vtkZLibDataCompressor"
    assert {e.get("format") for e in root.iter("DataArray")} == {"binary"}


def test_particles_bool_and_tensor_arrays(tmp_path, rng):
    n = 4
    flag = np.array([True, False, True, True])
    sig = rng.normal(size=(n, 3, 3))
    p = write_particles(tmp_path / "p.vtu", rng.normal(size=(n, 3)), np.ones(n),
                        {"broken": flag, "stress_Pa": sig})
    m = meshio.read(p)
    assert m.point_data["broken"].dtype == np.uint8
    np.testing.assert_array_equal(m.point_data["broken"], flag.astype(np.uint8))
    np.testing.assert_array_equal(m.point_data["stress_Pa"], sig.reshape(n, 9))


def test_particles_length_mismatch_names_array(tmp_path, rng):
    x = rng.normal(size=(5, 3))
    with pytest.raises(ValueError, match=r"point_data\['force_N'\] has 4 entries.*5 particles"):
        write_particles(tmp_path / "p.vtu", x, np.ones(5), {"force_N": np.zeros((4, 3))})
    with pytest.raises(ValueError, match=r"radii must have shape \(5,\)"):
        write_particles(tmp_path / "p.vtu", x, np.ones(6))
    with pytest.raises(ValueError, match="positions must have shape"):
        write_particles(tmp_path / "p.vtu", np.zeros((5, 2)), np.ones(5))
    with pytest.raises(ValueError, match="clashes"):
        write_particles(tmp_path / "p.vtu", x, np.ones(5), {"radius_m": np.ones(5)})
    with pytest.raises(ValueError, match="dtype"):
        write_particles(tmp_path / "p.vtu", x, np.ones(5), {"label": np.array(list("abcde"))})
    with pytest.raises(ValueError, match=r"\.vtu"):
        write_particles(tmp_path / "p.vtk", x, np.ones(5))
    assert not (tmp_path / "p.vtu").exists()


def test_bonds_roundtrip_exact(tmp_path, rng):
    n, nb = 20, 30
    x = rng.normal(size=(n, 3))
    i = rng.integers(0, n, nb)
    j = rng.integers(0, n, nb)
    cd = {
        "intact": rng.integers(0, 2, nb).astype(np.int8),
        "normal_stress_Pa": rng.normal(scale=1e6, size=nb),
        "shear_stress_Pa": rng.normal(scale=1e6, size=nb),
    }
    p = write_bonds(tmp_path / "b.vtu", x, i, j, cd)
    m = meshio.read(p)
    np.testing.assert_array_equal(m.points, x)
    np.testing.assert_array_equal(cell_block(m, "line"), np.stack([i, j], 1))
    for k, v in cd.items():
        got = m.cell_data[k][0]
        assert got.dtype == v.dtype
        np.testing.assert_array_equal(got, v)


def test_bonds_errors(tmp_path, rng):
    x = rng.normal(size=(5, 3))
    with pytest.raises(ValueError, match="bond_i has 2 entries but bond_j has 3"):
        write_bonds(tmp_path / "b.vtu", x, [0, 1], [2, 3, 4])
    with pytest.raises(ValueError, match="bond_j has 1 indices outside 0..4, first 5"):
        write_bonds(tmp_path / "b.vtu", x, [0, 1], [2, 5])
    with pytest.raises(ValueError, match=r"cell_data\['intact'\] has 3 entries.*2 bonds"):
        write_bonds(tmp_path / "b.vtu", x, [0, 1], [2, 3], {"intact": [1, 1, 0]})


def test_empty_particles_and_bonds_are_valid_files(tmp_path):
    p = write_particles(tmp_path / "p.vtu", np.zeros((0, 3)), np.zeros(0),
                        {"velocity_m_s": np.zeros((0, 3))})
    b = write_bonds(tmp_path / "b.vtu", np.ones((3, 3)), [], [], {"intact": np.zeros(0, np.int8)})
    for f, arrays in [(p, {"radius_m": ("Float64", None), "velocity_m_s": ("Float64", "3")}),
                      (b, {"intact": ("Int8", None)})]:
        piece = ET.parse(f).getroot().find("UnstructuredGrid/Piece")
        assert piece.get("NumberOfPoints") == "0" and piece.get("NumberOfCells") == "0"
        declared = {e.get("Name"): (e.get("type"), e.get("NumberOfComponents"))
                    for e in piece.iter("DataArray")}
        for k, v in arrays.items():
            assert declared[k] == v
        assert {"Points", "connectivity", "offsets", "types"} <= set(declared)


def test_write_mesh_roundtrip(tmp_path):
    m = cylinder(0.1, 0.3, 12, center=(0, 0, 0.15))
    wear = np.linspace(0, 1e-6, m.n_faces)
    p = write_mesh(tmp_path / "rotor.vtu", m, {"wear_m": wear})
    r = meshio.read(p)
    np.testing.assert_array_equal(r.points, m.vertices)
    np.testing.assert_array_equal(cell_block(r, "triangle"), m.faces)
    np.testing.assert_array_equal(r.cell_data["wear_m"][0], wear)
    b = box([0, 0, 0], [1, 1, 1])
    r = meshio.read(write_mesh(tmp_path / "box.vtu", (b.vertices, b.faces)))
    np.testing.assert_array_equal(cell_block(r, "triangle"), b.faces)
    with pytest.raises(ValueError, match=r"cell_data\['wear_m'\] has 3 entries.*12 faces"):
        write_mesh(tmp_path / "x.vtu", b, {"wear_m": np.zeros(3)})
    with pytest.raises(ValueError, match="outside"):
        write_mesh(tmp_path / "x.vtu", (b.vertices, b.faces + 1))


def test_overwrite_leaves_no_temporary_files(tmp_path, rng):
    for _ in range(2):
        write_particles(tmp_path / "out" / "p.vtu", rng.normal(size=(3, 3)), np.ones(3))
    assert os.listdir(tmp_path / "out") == ["p.vtu"]


def test_pvd_collection_time_order_relative_paths(tmp_path, rng):
    out = tmp_path / "run"
    pvd = PvdCollection(out / "particles.pvd")
    times = [2e-3, 0.0, 1e-3]
    for k, t in enumerate(times):
        f = write_particles(out / "vtk" / f"p_{k:04d}.vtu", rng.normal(size=(3, 3)), np.ones(3))
        pvd.add(t, f)
        pvd.save()  # safe to save after every step
    root = ET.parse(out / "particles.pvd").getroot()
    assert root.tag == "VTKFile" and root.get("type") == "Collection"
    ds = root.findall("Collection/DataSet")
    assert [float(d.get("timestep")) for d in ds] == sorted(times)
    assert [d.get("file") for d in ds] == ["vtk/p_0001.vtu", "vtk/p_0002.vtu", "vtk/p_0000.vtu"]
    for d in ds:
        assert (out / d.get("file")).is_file()
    assert len(pvd) == 3
    assert [e[0] for e in pvd.entries] == sorted(times)


def test_pvd_parts_duplicates_and_errors(tmp_path):
    pvd = PvdCollection(tmp_path / "all.pvd")
    pvd.add(0.5, tmp_path / "b.vtu", part=1)
    pvd.add(0.5, tmp_path / "a.vtu", part=0)
    pvd.add(0.1, tmp_path / "sub" / "c.vtu")
    pvd.add(0.5, tmp_path / "d.vtu", part=1)   # replaces b.vtu: same time and part
    pvd.add(0.5, tmp_path / "b.vtu", part=1)   # and back
    with pytest.raises(ValueError, match="finite"):
        pvd.add(float("nan"), tmp_path / "e.vtu")
    ds = ET.parse(pvd.save()).getroot().findall("Collection/DataSet")
    assert [(d.get("timestep"), d.get("part"), d.get("file")) for d in ds] == [
        ("0.1", "0", "sub/c.vtu"), ("0.5", "0", "a.vtu"), ("0.5", "1", "b.vtu")]
    with pytest.raises(ValueError, match=r"\.pvd"):
        PvdCollection(tmp_path / "x.xml")


def test_pvd_file_outside_its_folder(tmp_path):
    pvd = PvdCollection(tmp_path / "series" / "s.pvd")
    pvd.add(0.0, tmp_path / "frames" / "f0.vtu")
    ds = ET.parse(pvd.save()).getroot().find("Collection/DataSet")
    assert ds.get("file") == "../frames/f0.vtu"
