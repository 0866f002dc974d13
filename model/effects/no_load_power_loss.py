"""The mill's no-load power loss: bearing friction and windage.

The shaft power a mill draws without feed goes into its bearings and seals (a friction
torque, power rising linearly with speed) and into the air the hammers pump (windage,
power rising with the cube of speed). The DEM sees neither: its shaft power is the work of
the rotor on the material. With the effect on, the mill's shaft power and energy include
P_loss = omega (T_b + k_w omega^2), with or without feed.

Typical size: T_b = 0.25 N m and k_w = 1.5e-6 W s^3 (75 W + 40 W = 115 W at 2840 r/min: a
small hammer mill's idle draw, 10-20 % of its rated 1-2 kW).
"""
from model.effects.base import Effect, Parameter


def power_loss_W(params, omega_rad_s):
    w = abs(float(omega_rad_s))
    return w * (params["bearing_torque_N_m"] + params["windage_W_s3"] * w * w)


EFFECT = Effect(
    name="no_load_power_loss",
    description="Bearing friction and windage: shaft power omega (T_b + k_w omega^2), "
                "present without feed.",
    parameters=(Parameter("bearing_torque_N_m", "N m", 0.0, 5.0, 0.25, 0.0,
                          "T_b: friction torque of bearings and seals"),
                Parameter("windage_W_s3", "W s^3", 0.0, 3e-5, 1.5e-6, 0.0,
                          "k_w: windage coefficient (power / omega^3)")),
    scenarios=("mill",),
    typical_note="T_b = 0.25 N m, k_w = 1.5e-6 W s^3 (115 W at 2840 r/min)",
    power_loss_W=power_loss_W,
    surrogate="power",
)
