#!/usr/bin/env python3
"""The poured heap of `tests/granular.rs` (`pour`, `Pour::RAFTS`) in LAMMPS, as a reference for how
long such a heap takes to come to rest and the angle it stands at.

960 spheres of 1 m and 157 kg are poured onto flat ground as 60 rafts of 4 x 4 (spacing 1.3 m,
each particle moved up to 0.15 m, the raft centred within 0.6 m of the axis), one every 0.6 s,
each 1.5 m above the highest particle within 3.5 m of the axis. Then the heap settles; printed
are the time after which every particle stays under 1 mm/s (counted, as in the test, from one
interval after the last raft) and the flank's angle by the test's `repose_angle`.

The contacts are the dry preset's, in LAMMPS's `pair_style granular`:
- normal: Hooke k = 2e5 N/m with a dashpot clamped at zero force (`limit_damping`), its
  coefficient per effective mass set so that a head-on pair rebounds at e = 0.2 (the crate's
  `DemParams::damping_ratio`: zeta 0.731 for the clamped dashpot);
- tangential: `linear_history`, k_t = 2/7 k, dashpot 1/2 of the normal one, Coulomb mu_p 0.5;
- rolling: `sds` (spring-dashpot-slider on the rolling displacement), torque at most
  mu_r r_eff F_n with mu_r 0.4, the budget the crate's rolling slider has (`--mu-r`);
- ground: the same law against the plane z = 0 (the crate's ground is a Coulomb impulse law with
  mu 0.5 and e 0.2 and the same rolling budget; close, not the same).

    LD_LIBRARY_PATH=<venv>/lib <venv>/bin/python crates/avalanche-run/lammps_heap_pour.py [--mu-r 0.4] [--dt 0.0035] [--seed 7] [--rafts 60]

`--radius R` pours spheres of radius R instead (the test's `Pour::radius`): every length (field,
spacing, jitter, drop, the axis's neighbourhood) scales by R / 0.5 m, the mass by its cube and the
interval between rafts by its square root; `--spring` sets k (the contacts' other coefficients
are ratios and restitutions, so they follow).

Needs PyPI's `lammps` and `mpich` in a venv (`pip install lammps mpich`); the venv's `lib` must be
on LD_LIBRARY_PATH for libmpi.
"""

import argparse
import math
import random

import lammps

MASS = 157.0
RADIUS = 0.5
TANGENTIAL_RATIO = 2.0 / 7.0
TANGENTIAL_DAMPING = 0.5
MU_P = 0.5
RESTITUTION = 0.2


def clamped_restitution(zeta, n=100_000):
    """Rebound speed of a unit head-on approach under d'' = -max(d + 2 zeta d', 0) (unit omega)."""
    dt = math.pi / n
    d, u = 0.0, 1.0
    while True:
        f = max(d + 2.0 * zeta * u, 0.0)
        u -= f * dt
        d += u * dt
        if d < 0.0:
            return -u


def damping_ratio(e):
    lo, hi = 0.0, 3.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if clamped_restitution(mid) > e:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def repose_angle(pos, radius):
    """The test's `repose_angle`: least-squares slope of the highest top against distance from the
    centroid's axis, over radial bins 2..8 of 10 out to the heap's extent."""
    cx = sum(p[0] for p in pos) / len(pos)
    cy = sum(p[1] for p in pos) / len(pos)
    radial = [math.hypot(p[0] - cx, p[1] - cy) for p in pos]
    extent = max(radial)
    bins = 10
    top = [-math.inf] * bins
    for p, r in zip(pos, radial):
        b = min(int(r / extent * bins), bins - 1)
        top[b] = max(top[b], p[2] + radius)
    pts = [((b + 0.5) / bins * extent, top[b]) for b in range(2, 8) if math.isfinite(top[b])]
    n = len(pts)
    sx = sum(x for x, _ in pts)
    sy = sum(y for _, y in pts)
    sxx = sum(x * x for x, _ in pts)
    sxy = sum(x * y for x, y in pts)
    slope = (n * sxy - sx * sy) / (n * sxx - sx * sx)
    return math.degrees(math.atan(-slope))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mu-r", type=float, default=0.4, help="rolling friction (torque per r_eff F_n)")
    ap.add_argument("--dt", type=float, default=0.0035, help="time step (s), the crate's substep")
    ap.add_argument("--settle", type=float, default=14.0, help="settling time after the pour (s)")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--rafts", type=int, default=60, help="rafts of 16 to pour")
    ap.add_argument("--radius", type=float, default=RADIUS, help="particle radius (m); the pour scales with it")
    ap.add_argument("--spring", type=float, default=2.0e5, help="normal spring k (N/m)")
    args = ap.parse_args()

    s = args.radius / RADIUS
    radius, mass, spring = args.radius, MASS * s**3, args.spring
    m_eff = mass / 2.0
    zeta = damping_ratio(RESTITUTION)
    gamma_n = 2.0 * zeta * math.sqrt(spring / m_eff)  # per effective mass (1/s)
    k_t = TANGENTIAL_RATIO * spring
    # The rolling spring as stiff as the tangential one, its dashpot the tangential one's
    # (N s/m): close to the crate's rigid rolling slider.
    gamma_r = TANGENTIAL_DAMPING * gamma_n * m_eff
    law = (
        f"hooke {spring} {gamma_n} tangential linear_history {k_t} {TANGENTIAL_DAMPING} {MU_P} "
        f"rolling sds {k_t} {gamma_r} {args.mu_r} damping mass_velocity limit_damping"
    )
    density = mass / (4.0 / 3.0 * math.pi * radius**3)

    lmp = lammps.lammps(cmdargs=["-log", "none", "-screen", "none"])
    for line in [
        "units si",
        "atom_style sphere",
        "atom_modify map array",
        "boundary f f f",
        "comm_modify vel yes",
        f"region box block 0 {64 * s} 0 {64 * s} {-s} {40 * s} units box",
        "create_box 1 box",
        f"neighbor {0.3 * s} bin",
        "neigh_modify delay 0 every 1 check yes",
        "pair_style granular",
        f"pair_coeff * * {law}",
        "fix integrate all nve/sphere",
        "fix gravity all gravity 9.81 vector 0 0 -1",
        f"fix ground all wall/gran granular {law} zplane 0.0 NULL",
        f"timestep {args.dt}",
        "thermo 0",
        # As on the crate's 64 m field, particles that leave it are gone (counted below).
        "thermo_modify lost ignore",
    ]:
        lmp.command(line)

    rng = random.Random(args.seed)
    side, interval, drop, rafts = 4, 0.6 * math.sqrt(s), 1.5 * s, args.rafts
    chunk = round(interval / args.dt)
    axis = (32.0 * s, 32.0 * s)
    top = 0.0
    half = (side - 1) / 2.0
    for _ in range(rafts):
        cx = axis[0] + rng.uniform(-0.6, 0.6) * s
        cy = axis[1] + rng.uniform(-0.6, 0.6) * s
        for i in range(side * side):
            x = cx + (((i % side) - half) * 1.3 + rng.uniform(-0.15, 0.15)) * s
            y = cy + (((i // side) - half) * 1.3 + rng.uniform(-0.15, 0.15)) * s
            z = top + drop + rng.uniform(-0.15, 0.15) * s
            lmp.command(f"create_atoms 1 single {x} {y} {z} units box")
        lmp.command(f"set type 1 diameter {2 * radius}")
        lmp.command(f"set type 1 density {density}")
        lmp.command(f"run {chunk} post no")
        pos = positions(lmp)
        near = [p[2] for p in pos if math.hypot(p[0] - axis[0], p[1] - axis[1]) < 3.5 * s]
        top = max(near, default=0.0)

    check = round(0.1 / args.dt)
    t, rest = 0.0, None
    while t < args.settle:
        lmp.command(f"run {check} post no")
        t += check * args.dt
        vmax = max(math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2) for v in velocities(lmp))
        if vmax < 1e-3:
            rest = rest if rest is not None else t
        else:
            rest = None
    pos = positions(lmp)
    lost = rafts * side * side - len(pos)
    print(f"LAMMPS {lmp.version()}, radius {radius} m, k {spring} N/m, mu_p {MU_P}, mu_r {args.mu_r}, e {RESTITUTION} (zeta {zeta:.3f}), dt {args.dt} s")
    print(f"{len(pos)} particles ({lost} lost), angle of repose {repose_angle(pos, radius):.1f} deg")
    print("every particle < 1 mm/s after", "not within the run" if rest is None else f"{rest:.1f} s")


def positions(lmp):
    n = lmp.get_natoms()
    x = lmp.extract_atom("x")
    return [(x[i][0], x[i][1], x[i][2]) for i in range(n)]


def velocities(lmp):
    n = lmp.get_natoms()
    v = lmp.extract_atom("v")
    return [(v[i][0], v[i][1], v[i][2]) for i in range(n)]


if __name__ == "__main__":
    main()
