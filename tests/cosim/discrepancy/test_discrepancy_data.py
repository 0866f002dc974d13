"""Measured-data files: the formats read, and every kind of bad file refused with the file,
the row and the column named."""
import pytest

from cosim.discrepancy.data import DataError, read_measured, read_table
from cosim.discrepancy.features import curve_features, observations

CURVE = ("test_id,direction,diameter_mm,length_mm,loading_speed_mm_s,displacement_mm,force_N\n"
         "T1,axial,14,37.5,0.1,0.0,0\nT1,axial,14,37.5,0.1,1.0,400\nT1,axial,14,37.5,0.1,2.0,800\n"
         "T1,axial,14,37.5,0.1,3.0,1000\nT1,axial,14,37.5,0.1,3.5,600\n"
         "T2,axial,14,37.5,0.1,0.0,0\nT2,axial,14,37.5,0.1,1.0,420\nT2,axial,14,37.5,0.1,2.0,840\n"
         "T2,axial,14,37.5,0.1,3.0,1100\nT2,axial,14,37.5,0.1,3.5,500\n")
MILL = ("run_id,rotor_speed_rpm,fed_mass_kg,time_s,breakage_rate,shaft_power_W\n"
        "M1,2840,0.02,5,0.2,900\nM1,2840,0.02,10,0.4,950\nN1,2840,0,5,,110\nN1,2840,0,10,,112\n")


def _write(tmp_path, name, text):
    (tmp_path / name).write_text(text)
    return tmp_path / name


def test_formats_are_read_into_observations(tmp_path):
    _write(tmp_path, "compression.csv", CURVE)
    _write(tmp_path, "mill.csv", MILL)
    _write(tmp_path, "compression_summary.csv",
           "test_id,direction,diameter_mm,length_mm,loading_speed_mm_s,F_R_N,L_mm\n"
           "S1,radial,14,37.5,1,700,2.1\nS2,radial,14,37.5,1,720,2.0\n")
    m = read_measured(tmp_path)
    assert m.files == ["compression.csv", "compression_summary.csv", "mill.csv"]
    obs = observations(m)
    fr = [o for o in obs if o["feature"] == "F_R_N"]
    assert [list(o["values"]) for o in fr] == [[1000.0, 1100.0], [700.0, 720.0]]
    noload = [o for o in obs if o["feature"] == "no_load_power_W"]
    assert len(noload) == 1 and noload[0]["values"][0] == pytest.approx(111.0)
    eta = [o for o in obs if o["feature"] == "breakage_rate"]
    assert [o["condition"]["time_s"] for o in eta] == [5.0, 10.0]


def test_curve_features_of_a_known_curve():
    d = [0, 0.5, 1, 1.5, 2, 2.5, 3, 4, 5]
    f = [0, 50, 100, 150, 200, 250, 300, 250, 150]
    c = curve_features(d, f)
    assert c["F_R_N"] == 300 and c["L_mm"] == 3
    assert c["initial_stiffness_N_mm"] == pytest.approx(100.0)   # fitted on 50, 100 N
    assert c["post_peak_slope_N_mm"] == pytest.approx((150 - 300) / 2)   # first point < 210 N


@pytest.mark.parametrize("name, text, words", [
    ("compression.csv", CURVE.replace("force_N", "force"), ["compression.csv", "'force' has no unit", "force_N"]),
    ("compression.csv", CURVE.replace("force_N", "force_kN"), ["unit not accepted", "force_N"]),
    ("compression.csv", CURVE.replace("force_N", "force_N,colour"), ["unknown column 'colour'"]),
    ("compression.csv", CURVE.replace("T1,axial,14,37.5,0.1,2.0,800", "T1,axial,14,37.5,0.1,0.5,800"),
     ["row 4", "displacement_mm", "does not increase", "'T1'"]),
    ("compression.csv", CURVE.replace("T1,axial,14,37.5,0.1,1.0,400", "T1,axial,14,37.5,0.1,1.0,abc"),
     ["row 3", "column force_N", "'abc' is not a number"]),
    ("compression.csv", CURVE.replace("T2,axial,14,37.5,0.1,1.0,420", "T2,diagonal,14,37.5,0.1,1.0,420"),
     ["row 8", "column direction", "'diagonal'"]),
    ("compression.csv", CURVE.replace("T2,axial,14,37.5,0.1,2.0,840", "T2,axial,10,37.5,0.1,2.0,840"),
     ["row 9", "column diameter_mm", "differs"]),
    ("compression.csv", "", ["compression.csv", "empty"]),
    ("compression.csv", CURVE.splitlines()[0] + "\n", ["no data rows"]),
    ("mill.csv", MILL.replace("M1,2840,0.02,10,0.4,950", "M1,2840,0.02,4,0.4,950"),
     ["mill.csv", "row 3", "time_s", "does not increase"]),
    ("mill.csv", MILL.replace("M1,2840,0.02,10,0.4,950", "M1,2840,0.02,10,,950"),
     ["row 3", "breakage_rate", "only no-load runs"]),
    ("mill.csv", MILL.replace("0.2,900", "20,900"), ["row 2", "breakage_rate", "outside [0, 1]"]),
    ("mill.csv", MILL.replace("rotor_speed_rpm", "rotor_speed"), ["'rotor_speed' has no unit", "rotor_speed_rpm"]),
])
def test_bad_files_name_file_row_and_column(tmp_path, name, text, words):
    _write(tmp_path, name, text)
    with pytest.raises(DataError) as e:
        read_table(tmp_path / name)
    for w in words:
        assert w in str(e.value), (w, str(e.value))


def test_folder_without_known_files_is_refused(tmp_path):
    _write(tmp_path, "results.csv", "a,b\n1,2\n")
    with pytest.raises(DataError, match="none of compression.csv"):
        read_measured(tmp_path)
