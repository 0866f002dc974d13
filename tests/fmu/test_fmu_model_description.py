"""The built FMU's model description: FMI 2.0 co-simulation, fmpy-valid, exactly the
documented variables, each with a description, a unit (Reals) and a range."""
import math
import sys
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "fmu"))
import astramill_hammer_mill as slave  # noqa: E402  (the slave's variable tables)


def test_validates_with_no_problems(fmu_path):
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(fmu_path)) == []


def test_fmi2_cosimulation_with_state(fmu_path):
    from fmpy import read_model_description
    md = read_model_description(str(fmu_path))
    assert md.fmiVersion == "2.0"
    assert md.coSimulation is not None and md.modelExchange is None
    cs = md.coSimulation
    assert cs.modelIdentifier == "AstragalusHammerMill"
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    assert cs.canHandleVariableCommunicationStepSize


def test_exactly_the_documented_variables(fmu_path):
    from fmpy import read_model_description
    md = read_model_description(str(fmu_path))
    by = {}
    for v in md.modelVariables:
        by.setdefault(v.causality, set()).add(v.name)
    assert by.pop("input") == {x[0] for x in slave.INPUTS}
    assert by.pop("output") == {x[0] for x in slave.OUTPUTS}
    assert by.pop("parameter") == {x[0] for x in slave.PARAMETERS}
    assert by == {}
    # and the README's variables table lists every one of them
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    for v in md.modelVariables:
        assert f"`{v.name}`" in readme, v.name


def test_descriptions_units_ranges(fmu_path):
    from fmpy import read_model_description
    md = read_model_description(str(fmu_path))
    units = {u.name: u for u in md.unitDefinitions}
    assert math.isclose(units["rpm"].baseUnit.factor, 2 * math.pi / 60)
    assert units["rpm"].baseUnit.rad == 1 and units["rpm"].baseUnit.s == -1
    assert math.isclose(units["kWh/t"].baseUnit.factor, 3600.0)
    for v in md.modelVariables:
        assert v.description and len(v.description) > 10, v.name
        if v.type == "Real":
            assert v.unit in units, v.name
        if v.causality == "parameter":
            assert v.variability == "fixed" and v.start is not None, v.name
            if v.type != "String":
                assert v.min is not None and v.max is not None, v.name
        if v.causality == "input":
            assert v.variability == "continuous" and v.min is not None and v.max is not None
        if v.type in ("Integer", "String"):
            assert v.variability != "continuous", v.name
    rs = next(v for v in md.modelVariables if v.name == "rotor_speed_rpm")
    assert rs.unit == "rpm"


def test_outputs_have_initial_unknowns(fmu_path):
    from fmpy import read_model_description
    md = read_model_description(str(fmu_path))
    outs = [v for v in md.modelVariables if v.causality == "output"]
    assert {u.variable.name for u in md.outputs} == {v.name for v in outs}
    assert {u.variable.name for u in md.initialUnknowns} == {v.name for v in outs}
    for u in md.outputs:  # no direct feedthrough: a step reads the inputs at its start
        assert u.dependencies == []


def test_bundles_the_model_package(fmu_path):
    names = zipfile.ZipFile(fmu_path).namelist()
    assert "resources/model/scenarios/mill/mill.py" in names
    assert "resources/model/parameters/astragalus_root_calibrated.json" in names
    assert "resources/astramill_bundle.json" in names
    assert not any("__pycache__" in n or ".numba_cache" in n for n in names)


def test_design_parameter_defaults_from_the_geometry_file(fmu_path):
    import json
    from fmpy import read_model_description
    md = read_model_description(str(fmu_path))
    geo = json.loads((Path(__file__).resolve().parents[2] / "model" / "parameters" /
                      "hammer_mill_geometry.json").read_text())
    start = {v.name: v.start for v in md.modelVariables}
    assert int(start["hammer_count"]) == geo["rotor"]["hammer_count"]
    assert float(start["tip_clearance_m"]) == geo["rotor"]["tip_clearance_m"]
    assert float(start["chamber_width_m"]) == geo["chamber"]["width_m"]
    assert float(start["screen_span_deg"]) == geo["screen"]["span_deg"]


def test_a_fines_law_file_reaches_the_mill(tmp_path):
    """Parameter fines_law_file: the mill the FMU builds grinds by that law (one law for
    every element size); empty: the bundled law fitted at the element radius."""
    import json
    from fmu.astramill_hammer_mill import build_mill
    from model.scenarios.mill.fines import load_fines_law
    law = tmp_path / "law.json"
    law.write_text(json.dumps(dict(law=dict(f_mat_kg_J_m=0.25, xWmin_J_m_kg=1e-3,
                                            progeny_exponent=1.5, class_ratio=2.0))))
    m = build_mill(dict(screen_model="fines", fines_law_file=str(law), segment_pool=1))
    assert (m.fines.law.f_mat_kg_J_m, m.fines.law.progeny_exponent) == (0.25, 1.5)
    d = build_mill(dict(screen_model="fines", segment_pool=1))
    assert d.fines.law == load_fines_law(None, d.r_el)
    assert d.fines.law.f_mat_kg_J_m != 0.25


def test_the_reduced_fidelity_takes_its_calibrations_element_size():
    """fidelity 'reduced': element_radius_m left at its default or set to the size the
    reduced model was calibrated at runs; any other size is refused by name."""
    import pytest
    from fmu.astramill_hammer_mill import build_mill
    from model.scenarios.mill.population_balance import load_reduced
    from model.scenarios.mill.settings import DEFAULT_ELEMENT_RADIUS_M
    from model.validation import ParameterError
    cal = float(load_reduced().meta.get("element_radius_m") or DEFAULT_ELEMENT_RADIUS_M)
    for r in (DEFAULT_ELEMENT_RADIUS_M, cal):
        m = build_mill(dict(fidelity="reduced", element_radius_m=r))
        assert m.observe()["eta"] == 0.0
    with pytest.raises(ParameterError, match="element_radius_m"):
        build_mill(dict(fidelity="reduced", element_radius_m=0.9e-3))
