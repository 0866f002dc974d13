"""Bad parameters, bad inputs and a missing root model file: a non-OK FMI status and a log
line naming the variable, the value and the allowed range, with the importer (fmpy, libcosim)
still alive afterwards. Each case runs in its own process."""
import pytest

from tests.conftest import run_script

pytestmark = pytest.mark.integration

CASES = {
    "bad_parameter": ({"hammer_count": 0}, {}, ["hammer_count", "0", "[1, 64]"]),
    "bad_input": ({"segment_pool": 1}, {"rotor_speed_rpm": 5000.0},
                  ["rotor_speed_rpm", "5000", "[0, 4000]"]),
    "missing_root_model": ({"root_model_file": "/nonexistent/root.json"}, {},
                           ["/nonexistent/root.json", "not found"]),
    "inconsistent_geometry": ({"hammer_length_m": 0.08}, {}, ["hammer", "hub"]),
    "bad_screen_model": ({"screen_model": "sieve"}, {}, ["screen_model", "sieve", "fines"]),
    "bad_fidelity": ({"fidelity": "fast"}, {}, ["fidelity", "fast", "reduced"]),
    "missing_fines_law": ({"screen_model": "fines", "fines_law_file": "/nonexistent/law.json"}, {},
                          ["fines_law_file", "/nonexistent/law.json", "no such file"]),
    "reduced_other_root": ({"fidelity": "reduced", "root_model_file": "ROOT_COPY"}, {},
                           ["root_model_file", "reduced", "calibrated for the root model"]),
}


@pytest.mark.parametrize("case", list(CASES))
def test_fmpy_gets_a_non_ok_status_and_a_readable_log(fmu_path, tmp_path, case):
    params, inputs, words = CASES[case]
    if "ROOT_COPY" in params.values():   # another root model (a weaker bond): not the calibrated one
        import json
        from model.parameters import load_root_model
        d = json.loads(open(load_root_model().source_path).read())
        d["bond"]["critical_normal_stress_Pa"] *= 0.9
        p = tmp_path / "other_root.json"
        p.write_text(json.dumps(d))
        params = {k: (str(p) if v == "ROOT_COPY" else v) for k, v in params.items()}
    code = f"""
    import json
    from fmpy.fmi1 import FMICallException
    from cosim.fmu_driver import FmpyInstance
    inst = FmpyInstance({str(fmu_path)!r}, "bad", {params!r})
    inst.set({inputs!r})
    try:
        inst.step(1e-3)
        status = 0
    except FMICallException as e:
        status = e.status
    out = inst.get()
    inst.free()
    print(json.dumps(dict(status=status, log=[m["message"] for m in inst.log if m["status"] > 0],
                          outputs=out, alive=True)))
    """
    out, _ = run_script(code, tmp_path)
    assert out["alive"] and out["status"] == 2, out  # fmi2Discard
    text = "\n".join(out["log"])
    for w in words:
        assert w in text, (w, text)
    assert all(v == v for v in out["outputs"].values())  # no NaN outputs


@pytest.mark.parametrize("case", ["bad_parameter", "bad_input", "missing_root_model"])
def test_libcosim_gets_a_failed_step_and_survives(fmu_path, tmp_path, case):
    params, inputs, words = CASES[case]
    if "ROOT_COPY" in params.values():   # another root model (a weaker bond): not the calibrated one
        import json
        from model.parameters import load_root_model
        d = json.loads(open(load_root_model().source_path).read())
        d["bond"]["critical_normal_stress_Pa"] *= 0.9
        p = tmp_path / "other_root.json"
        p.write_text(json.dumps(d))
        params = {k: (str(p) if v == "ROOT_COPY" else v) for k, v in params.items()}
    code = f"""
    import json
    from cosim.fmu_driver import run_libcosim
    inp = [(0.0, dict({{"rotor_speed_rpm": 2840.0}}, **{inputs!r}))]
    r = run_libcosim({str(fmu_path)!r}, {params!r}, inp, stop_time_s=0.002, step_s=1e-3,
                     log_level="trace")
    print(json.dumps(dict(status=r["status"], alive=True)), flush=True)
    """
    out, proc = run_script(code, tmp_path)
    assert out["alive"] and out["status"].startswith("step 1"), out
    text = proc.stdout + proc.stderr
    for w in words:
        assert w in text, (w, text[-3000:])
