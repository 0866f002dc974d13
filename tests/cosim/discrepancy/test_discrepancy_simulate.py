"""The workflow's mill runs are the mill's own: at strength scale 1 bit for bit what
``run_mill`` gives the root model with the fragment screen model (the workflow's mill
experiment measures the bonds' breakage, where its candidate effects act); the strength scale multiplies the corrected elements'
critical stresses; the loss the workflow adds is what the mill itself adds."""
import numpy as np

from cosim.discrepancy.simulate import mill_item, run_mill_batch
from model.parameters import load_root_model
from model.scenarios.mill import MillSettings, run_mill


def test_mill_batch_is_the_mill():
    root = load_root_model()
    a = run_mill_batch(mill_item(root, 2840.0, 0.0053, [0.01, 0.02], 3))
    b = run_mill(root, MillSettings(rotor_speed_rpm=2840.0, n_segments=1, duration_s=0.02,
                                    output_every_s=0.005, seed=3, snapshot_times_s=[],
                                    fragment_times_s=[], screen_model="fragments"))
    assert np.array_equal(a["curve"]["energy_J"], b.series["energy_J"])
    assert a["result"]["breakage_rate"][-1] == np.interp(0.02, b.series["time_s"], b.series["eta"])
    e = np.interp([0.0, 0.01, 0.02], b.series["time_s"], b.series["energy_J"])
    assert np.allclose(a["result"]["shaft_power_W"], np.diff(e) / 0.01)
    # the root's effects never reach the mill's DEM through the workflow's items
    lossy = root.with_effects(no_load_power_loss=dict(bearing_torque_N_m=0.3))
    assert mill_item(lossy, 2840.0, 0.0053, [0.01], 3)["model"]["effects"] == {}
