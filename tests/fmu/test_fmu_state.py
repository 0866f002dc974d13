"""FMU state: getFMUstate/setFMUstate rolls back and repeats a step exactly, and a serialized
state continues exactly in a new instance in another process."""
import textwrap

import pytest

from tests.conftest import run_script

pytestmark = pytest.mark.integration

COMMON = """
import json, sys, ctypes
from cosim.fmu_driver import FmpyInstance
FMU = sys.argv[1] if len(sys.argv) > 1 else None

def drive(inst, k0, k1, out):
    for k in range(k0, k1):
        inst.set({"rotor_speed_rpm": 3000.0 if k < 15 else 3400.0,
                  "feed_rate_kg_s": 1.0 if k < 3 else 0.0})
        inst.step(1e-3)
        out.append(inst.get())
    return out
"""


def test_get_set_state_rolls_back_a_step_exactly(fmu_path, tmp_path):
    code = COMMON + textwrap.dedent(f"""
    inst = FmpyInstance({str(fmu_path)!r}, "m", {{"segment_pool": 2}})
    drive(inst, 0, 30, [])
    s = inst.fmu.getFMUstate()
    first = drive(inst, 30, 34, [])
    inst.fmu.setFMUstate(s)
    inst.t = 0.030
    again = drive(inst, 30, 34, [])
    inst.fmu.setFMUstate(s)  # a state can be restored more than once
    inst.t = 0.030
    third = drive(inst, 30, 34, [])
    inst.fmu.freeFMUstate(s)
    # serialize at 34 ms and continue to 38 ms here; a new instance continues from the bytes
    s2 = inst.fmu.getFMUstate()
    data = inst.fmu.serializeFMUstate(s2)
    inst.fmu.freeFMUstate(s2)
    open("state.bin", "wb").write(bytes(data))
    cont = drive(inst, 34, 38, [])
    inst.free()
    print(json.dumps(dict(first=first, again=again, third=third, cont=cont, nbytes=len(data))))
    """)
    out, _ = run_script(code, tmp_path)
    assert out["first"] == out["again"] == out["third"]
    assert out["first"][-1]["energy_J"] > out["first"][0]["energy_J"] > 0  # the mill does run
    # the mill's default screen model: fines pass the screen within the restored steps, so
    # the restore carries the elements' size classes and the screen's bookkeeping too
    assert out["first"][-1]["breakage_rate"] > out["first"][0]["breakage_rate"] > 0
    # a new instance in a fresh process, from the serialized bytes
    code2 = COMMON + textwrap.dedent(f"""
    inst = FmpyInstance({str(fmu_path)!r}, "fresh", {{"segment_pool": 2}})
    data = open("state.bin", "rb").read()
    s = inst.fmu.deSerializeFMUstate(data)
    inst.fmu.setFMUstate(s)
    inst.fmu.freeFMUstate(s)
    inst.t = 0.034
    cont = drive(inst, 34, 38, [])
    inst.free()
    print(json.dumps(dict(cont=cont)))
    """)
    out2, _ = run_script(code2, tmp_path)
    assert out2["cont"] == out["cont"]
    assert out["cont"][-1]["dem_time_s"] > out["first"][-1]["dem_time_s"]
