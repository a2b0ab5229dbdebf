"""Lab note: the robots' drive of a contact-free control period, emulated in compiled code and
compared with pymunk bit for bit (see README.md beside this file).

The emulation follows Chipmunk's own step (Munk2D, MIT licence: ``cpSpaceStep``,
``cpPivotJoint``, ``cpGearJoint``, ``cpBodyUpdatePosition`` / ``cpBodyUpdateVelocity``) for the
one case the env's robots are in between contacts: each robot a dynamic disc joined to a
kinematic control body by a pivot joint and a gear joint (anchors at the centres, no bias,
force and torque capped), no gravity, damping 1, no arbiters.  The state per robot is its
position, angle, velocity and turn rate, its control body's, and the two joints' accumulated
impulses (the warm start of the next sub-step).

Usage: ``python docs/lab_notes/chipmunk_drive_emulation/emulate.py [--out result.json]``
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numba as nb
import numpy as np

from deform_env.physics import PhysicsConfig, RobotConfig, World, step_worlds

# state columns: robot x y angle vx vy w | control x y angle vx vy w | pivot jAcc x y | gear jAcc
_FLT_MIN = 2.2250738585072014e-308  # CPFLOAT_MIN of cpvnormalize


@nb.njit(cache=True)
def drive(state, v, w, h, substeps, m_inv, i_inv, force, torque, prev_h, iterations):  # pragma: no cover - compiled
    """One control period of contact-free robots (``state`` updated in place); returns the
    space's last sub-step (Chipmunk's ``prev_dt``, which scales the warm start)."""
    n = state.shape[0]
    for _ in range(substeps):
        dt_coef = 0.0 if prev_h == 0.0 else h / prev_h
        for i in range(n):
            s = state[i]
            s[9] = v[i] * math.cos(s[2])  # the control body's velocity, from the robot's angle
            s[10] = v[i] * math.sin(s[2])
            s[11] = w[i]
            s[0] = s[0] + (s[3] + 0.0) * h  # positions first, with the velocities of the last sub-step
            s[1] = s[1] + (s[4] + 0.0) * h
            s[2] = s[2] + (s[5] + 0.0) * h
            s[6] = s[6] + (s[9] + 0.0) * h
            s[7] = s[7] + (s[10] + 0.0) * h
            s[8] = s[8] + (s[11] + 0.0) * h
            s[3] = s[3] * 1.0 + (0.0 + 0.0 * m_inv) * h  # velocity integration: damping 1, no force
            s[4] = s[4] * 1.0 + (0.0 + 0.0 * m_inv) * h
            s[5] = s[5] * 1.0 + 0.0 * i_inv * h
            s[3] = s[3] + (s[12] * dt_coef) * m_inv  # the joints' cached impulses
            s[4] = s[4] + (s[13] * dt_coef) * m_inv
            s[5] += (s[14] * dt_coef) * i_inv
        isum = 1.0 / (0.0 * 1.0 + 1.0 * i_inv)
        for _it in range(iterations):
            for i in range(n):
                s = state[i]
                jx, jy = 0.0 - (s[3] - s[9]), 0.0 - (s[4] - s[10])  # pivot: k = identity for one unit mass
                ox, oy = s[12], s[13]
                ax, ay = ox + jx, oy + jy
                lim = force * h
                if ax * ax + ay * ay > lim * lim:
                    inv = 1.0 / (math.sqrt(ax * ax + ay * ay) + _FLT_MIN)
                    ax, ay = ax * inv * lim, ay * inv * lim
                s[12], s[13] = ax, ay
                s[3] = s[3] + (ax - ox) * m_inv
                s[4] = s[4] + (ay - oy) * m_inv
                j = (0.0 - (s[5] * 1.0 - s[11])) * isum  # gear, ratio 1
                jold = s[14]
                jmax = torque * h
                acc = min(max(jold + j, -jmax), jmax)
                s[14] = acc
                s[5] += (acc - jold) * i_inv
        prev_h = h
    return prev_h


def compare(seed: int, periods: int, n: int, iterations: int | None = None, force_scale: float = 1.0) -> dict:
    """Random commands to n robots far apart in an empty world: pymunk against the emulation
    (``iterations``, ``force_scale``: an emulation that differs from pymunk's, to show that the
    comparison can fail)."""
    rng = np.random.default_rng(seed)
    rc, pc = RobotConfig(), PhysicsConfig()
    pos = np.column_stack([np.arange(n) * 8.0 - 4.0 * n, rng.uniform(-1, 1, n)])
    world = World([], np.array([[-200.0, -200.0], [200.0, 200.0]]), pos, rng.uniform(-3, 3, n), rc, pc)
    b0 = world.bodies[0]
    state = np.zeros((n, 15))
    for i, (b, c) in enumerate(zip(world.bodies, world.controls)):
        state[i, 0], state[i, 1], state[i, 2] = b.position.x, b.position.y, b.angle
        state[i, 6], state[i, 7], state[i, 8] = c.position.x, c.position.y, c.angle
    prev, first = 0.0, None
    for t in range(periods):
        v, w = rng.uniform(0, rc.v_max, n), rng.uniform(-rc.w_max, rc.w_max, n)
        world.step(v, w)
        prev = drive(state, v, w, pc.dt / pc.substeps, pc.substeps, 1.0 / b0.mass, 1.0 / b0.moment, rc.drive_force * force_scale, rc.drive_torque,
                     prev, world.space.iterations if iterations is None else iterations)
        ref = np.array([[b.position.x, b.position.y, b.angle, b.velocity.x, b.velocity.y, b.angular_velocity] for b in world.bodies])
        if first is None and not np.array_equal(ref, state[:, :6]):
            first = t
    return {"seed": seed, "periods": periods, "robots": n, "iterations": world.space.iterations if iterations is None else iterations,
            "force_scale": force_scale, "first_differing_period": first}


def timing(worlds: int = 1024) -> dict:
    """Microseconds per world and control period (4 robots, 5 sub-steps): the emulation against
    the compiled pymunk drive (``step_worlds``) of the same number of contact-free worlds."""
    rc, pc = RobotConfig(), PhysicsConfig()
    n = 4
    state = np.zeros((worlds * n, 15))
    v, w = np.full(worlds * n, 0.11), np.full(worlds * n, 0.3)
    h = pc.dt / pc.substeps
    drive(state, v, w, h, pc.substeps, 1.0, 181.4, rc.drive_force, rc.drive_torque, h, 20)
    t0 = time.perf_counter()
    for _ in range(50):
        drive(state, v, w, h, pc.substeps, 1.0, 181.4, rc.drive_force, rc.drive_torque, h, 20)
    emulated = (time.perf_counter() - t0) / 50 / worlds * 1e6
    ws = [World([], np.array([[-50.0, -50.0], [50.0, 50.0]]), np.array([[-6.0, 0.0], [-2.0, 0.0], [2.0, 0.0], [6.0, 0.0]]), np.zeros(4), rc, pc)
          for _ in range(worlds)]
    for x in ws:
        x.step(v[:n], w[:n])  # pymunk's own first step validates the bodies
    addr = (np.array([x.addresses[0] for x in ws], np.int64), np.concatenate([x.addresses[1] for x in ws]),
            np.concatenate([x.addresses[2] for x in ws]))
    clocks = np.zeros(worlds)
    ev = (np.zeros((worlds, n), np.int64), np.zeros((worlds, n), np.int64))
    for k, x in enumerate(ws):
        x.bind_clock(clocks[k : k + 1])
        x.bind_events(ev[0][k], ev[1][k])
    t0 = time.perf_counter()
    for _ in range(20):
        step_worlds(ws, v, w, addr, clocks, ev)
    pymunk_us = (time.perf_counter() - t0) / 20 / worlds * 1e6
    return {"worlds": worlds, "robots": n, "emulated_us": emulated, "pymunk_us": pymunk_us}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="write the result, stamped with the code version, to this JSON file")
    a = ap.parse_args()
    res = {"comparisons": [compare(s, 300, 3) for s in range(10)],
           "variants": [compare(0, 300, 3, force_scale=0.5)] + [compare(s, 300, 3, iterations=k) for k in (1, 2, 3, 5) for s in range(4)]
           + [compare(0, 300, 3, iterations=19)],
           "timing": timing()}
    for c in res["comparisons"] + res["variants"]:
        print(c)
    print(res["timing"])
    if a.out:
        from deform_env.provenance import provenance

        with open(a.out, "w") as f:
            json.dump({"provenance": provenance(1), **res}, f, indent=1)


if __name__ == "__main__":
    main()
