"""Parallel bond of Potyondy & Cundall (2004), incremental form, max-stress breakage.

A bond is an elastic cylinder of radius R_B between two spheres (A = pi R_B^2,
J = pi R_B^4 / 2, I = J / 2). Every step its force and moment grow from the relative
motion at the bond centre:

    dF_n = -S_n A v_n dt      dF_s = -S_s A v_s dt
    dM_n = -S_s J w_n dt      dM_b = -S_n I w_b dt

and the stored shear force and bending moment are first rotated with the bond (the
rotation that carries last step's normal to this step's, then the mean spin about it).
It breaks when the largest tensile stress -F_n/A + |M_b| R_B / I exceeds sigma_c or the
largest shear stress |F_s|/A + |M_n| R_B / J exceeds tau_c; a broken bond never re-forms.

Conventions: n points from j to i; v, w are the motion of i relative to j; F_n > 0 is
compression; all forces and moments returned act on i (j gets the opposite force, the
opposite moments, and the lever torque of -F_s about its own centre).
"""
import math

from numba import njit

SPEC = dict(slot="bond", choice="parallel_bond",
            params=("normal_stiffness_per_area_N_m3", "shear_stiffness_per_area_N_m3",
                    "critical_normal_stress_Pa", "critical_shear_stress_Pa", "bond_radius_m"),
            history=("normal_force_N", "shear_force_N_xyz", "twist_moment_Nm",
                     "bending_moment_Nm_xyz", "normal_xyz"),
            source="Potyondy & Cundall (2004), Int. J. Rock Mech. Min. Sci. 41, 1329-1364")

# below this spin angle per step, (cos, sin) come from their series (``spin_series``)
SPIN_SERIES_MAX = 1e-2


@njit(cache=True, inline="always")
def spin_series(spin):
    """(cos, sin) of a small spin angle by their series to 5th order: exact to round-off
    below 0.01 rad, branch-free (vectorises), wrong for large angles."""
    a2 = spin * spin
    return 1.0 - 0.5 * a2 + a2 * a2 / 24.0, spin * (1.0 - a2 / 6.0 + a2 * a2 / 120.0)


@njit(cache=True, inline="always")
def half_rotation(ox, oy, oz, nx, ny, nz):
    """The mid-step normal m = (o + n) / |o + n| of a bond whose normal turned from o to n,
    and the rotation o -> m, which is also m -> n (the same half-angle about o x n).

    Returns (mx, my, mz, kx, ky, kz, c, ic): the axis K = o x m = m x n = o x n / |o + n|,
    unnormalised (|K| = sine of the half angle), c = o.m = m.n = |o + n| / 2 its cosine
    and ic = 1 / (1 + c), as ``carry_half`` takes them. One square root and one division,
    branch-free (selects only, so it vectorises). A normal reversed in one step (|o + n|
    below 1e-12) has no defined half rotation: then m = n and no rotation (K = 0, c = 1).
    """
    mx, my, mz = ox + nx, oy + ny, oz + nz
    ml = math.sqrt(mx * mx + my * my + mz * mz)
    ok = ml > 1e-12
    r = 1.0 / (ml * (2.0 + ml))    # 1 / |o + n| = (2 + ml) r and 1 / (1 + c) = 2 ml r
    iml = (2.0 + ml) * r
    return (mx * iml if ok else nx, my * iml if ok else ny, mz * iml if ok else nz,
            (oy * nz - oz * ny) * iml if ok else 0.0,
            (oz * nx - ox * nz) * iml if ok else 0.0,
            (ox * ny - oy * nx) * iml if ok else 0.0,
            0.5 * ml if ok else 1.0, 2.0 * ml * r if ok else 0.5)


@njit(cache=True, inline="always")
def carry_half(vx, vy, vz, kx, ky, kz, c, ic, nx, ny, nz, cs, ss):
    """Carry a vector of the plane normal to o into the plane normal to n: the rotation
    with the unnormalised axis K (|K| = sin, cosine c, ic = 1 / (1 + c)) in Rodrigues'
    form  v' = c v + K x v + K (K.v) / (1 + c), then the spin about n,
    v'' = cs v' + ss n x v'; the component along n (round-off) is dropped."""
    dot = (kx * vx + ky * vy + kz * vz) * ic
    ux = c * vx + (ky * vz - kz * vy) + kx * dot
    uy = c * vy + (kz * vx - kx * vz) + ky * dot
    uz = c * vz + (kx * vy - ky * vx) + kz * dot
    wx = cs * ux + ss * (ny * uz - nz * uy)
    wy = cs * uy + ss * (nz * ux - nx * uz)
    wz = cs * uz + ss * (nx * uy - ny * ux)
    d = wx * nx + wy * ny + wz * nz
    return wx - d * nx, wy - d * ny, wz - d * nz


@njit(cache=True, inline="always")
def bond_stresses(fn, fsx, fsy, fsz, mn, mbx, mby, mbz, rb):
    """(sigma_max, tau_max) of a bond: tension positive.

    sigma = -F_n / A + |M_b| R_B / I and tau = |F_s| / A + |M_n| R_B / J with
    I = A R_B^2 / 4 and J = A R_B^2 / 2, written over the common 1 / (A R_B): one
    division (this runs for every bond every step)."""
    area = math.pi * rb * rb
    r = 1.0 / (area * rb)
    fs = math.sqrt(fsx * fsx + fsy * fsy + fsz * fsz)
    mb = math.sqrt(mbx * mbx + mby * mby + mbz * mbz)
    return (4.0 * mb - fn * rb) * r, (fs * rb + 2.0 * abs(mn)) * r


@njit(cache=True, inline="always")
def bond_energy(fn, fsx, fsy, fsz, mn, mbx, mby, mbz, rb, kn, ks):
    """Elastic energy stored in a bond (J)."""
    area = math.pi * rb * rb
    polar = 0.5 * math.pi * rb ** 4
    inertia = 0.5 * polar
    return (fn * fn / (2.0 * kn * area)
            + (fsx * fsx + fsy * fsy + fsz * fsz) / (2.0 * ks * area)
            + mn * mn / (2.0 * ks * polar)
            + (mbx * mbx + mby * mby + mbz * mbz) / (2.0 * kn * inertia))


def bond_section(rb):
    """(A, J, I) of a bond of radius rb (m^2, m^4, m^4)."""
    area = math.pi * rb ** 2
    polar = 0.5 * math.pi * rb ** 4
    return area, polar, 0.5 * polar
