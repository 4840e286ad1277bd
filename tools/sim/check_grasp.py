#!/usr/bin/env python3
"""Scripted IK grasp / place checks for the ace SO-101 MuJoCo model (assets/).

Uses MuJoCo's official Python wheel in a throwaway venv (nothing is installed in the repo):

    python3 -m venv /tmp/mjvenv && /tmp/mjvenv/bin/pip install mujoco==3.17.0 numpy
    /tmp/mjvenv/bin/python tools/sim/check_grasp.py grasp --n 20 --seed 1
    /tmp/mjvenv/bin/python tools/sim/check_grasp.py place --n 5 --seed 2
    /tmp/mjvenv/bin/python tools/sim/check_grasp.py reach          # IK reachability map
    /tmp/mjvenv/bin/python tools/sim/check_grasp.py bench          # physics steps/s

What it does (mirrors what the Rust backend is meant to do):
  * damped-least-squares IK on the 5 arm joints for site `grasp_center` (position, weight 1)
    plus soft orientation terms: approach axis (gripper -z) towards world -z and closing axis
    (gripper +x) towards the cube face normal nearest to the radial direction;
  * the arm is driven through the position actuators (ctrl = joint target), Cartesian
    segments are split into waypoints and each waypoint is solved warm-started;
  * grasp trial: approach above, descend, close, lift 8 cm, hold 1 s; success = the cube is
    >= 7 cm above its start height and still between the pads after the hold;
  * place trial: grasp, carry to slot_k, lower, open, retreat; success = cube centre within
    1 cm (xy) of the slot and resting on the table.
Numbers and their meaning are recorded in docs/sim-model.md.
"""
import argparse
import math
import os
import sys
import time

import mujoco
import numpy as np

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
SCENE = os.path.join(REPO, "assets", "scenes", "number_cubes.xml")

ARM_JOINTS = ["shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll"]
CUBE_HALF = 0.0125

# --- tunables (documented in docs/sim-model.md) -----------------------------------------
GRIP_OPEN = 0.7          # rad, gripper command while approaching (pads ~ 45 mm apart)
GRIP_CLOSE = -0.17       # rad, command to close (the force limit +-1 N.m sets the squeeze)
APPROACH_H = 0.06        # m, pre-grasp height of grasp_center above the cube centre
LIFT_H = 0.08            # m
W_APPROACH = 0.5         # orientation weight: approach axis -> world -z
W_CLOSE = 0.3            # orientation weight: closing axis -> cube face normal
W_PRE = 0.1              # approach weight at the pre-grasp pose
W_LIFT = 0.02            # approach weight while lifting / carrying (vertical not reachable high up)
IK_DAMP = 1e-4           # lambda^2
IK_STEP = 0.2            # rad, per-iteration clamp
IK_ITERS = 200
PAN_AXIS = (0.0388, 0.0)  # m, world xy of the shoulder_pan axis
HOME = np.array([0.0, -1.2, 1.0, 1.2, 0.0])   # arm folded, gripper down (set from 'reach')


def skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


class Sim:
    def __init__(self, path=SCENE):
        t0 = time.perf_counter()
        self.m = mujoco.MjModel.from_xml_path(path)
        self.load_s = time.perf_counter() - t0
        self.d = mujoco.MjData(self.m)
        self.scratch = mujoco.MjData(self.m)
        m = self.m
        self.qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in ARM_JOINTS])
        self.dadr = np.array([m.jnt_dofadr[m.joint(j).id] for j in ARM_JOINTS])
        self.lo = np.array([m.jnt_range[m.joint(j).id][0] for j in ARM_JOINTS])
        self.hi = np.array([m.jnt_range[m.joint(j).id][1] for j in ARM_JOINTS])
        self.act = np.array([m.actuator(j).id for j in ARM_JOINTS])
        self.grip_act = m.actuator("gripper").id
        self.grip_q = m.jnt_qposadr[m.joint("gripper").id]
        self.site = m.site("grasp_center").id
        self.cubes = [m.body(i).name for i in range(m.nbody) if m.body(i).name.startswith("cube_")]
        self.pads = {m.geom("fixed_pad").id, m.geom("moving_pad").id}

    # --- state helpers -------------------------------------------------------------------
    def reset(self, arm_q=HOME, grip=GRIP_OPEN):
        mujoco.mj_resetData(self.m, self.d)
        self.d.qpos[self.qadr] = arm_q
        self.d.qpos[self.grip_q] = grip
        self.d.ctrl[self.act] = arm_q
        self.d.ctrl[self.grip_act] = grip
        mujoco.mj_forward(self.m, self.d)

    def cube_qadr(self, name):
        return self.m.jnt_qposadr[self.m.body(name).jntadr[0]]

    def set_cube(self, name, x, y, yaw=0.0, z=CUBE_HALF):
        a = self.cube_qadr(name)
        self.d.qpos[a:a + 3] = (x, y, z)
        self.d.qpos[a + 3:a + 7] = (math.cos(yaw / 2), 0, 0, math.sin(yaw / 2))
        mujoco.mj_forward(self.m, self.d)

    def park_cubes(self, keep):
        """Move all cubes but `keep` far out of the way (table corner, stacked apart)."""
        for i, c in enumerate(self.cubes):
            if c != keep:
                self.set_cube(c, -0.12 + 0.035 * (i % 3), 0.36 - 0.035 * (i // 3))

    def cube_pos(self, name):
        return self.d.xpos[self.m.body(name).id].copy()

    def cube_yaw(self, name):
        q = self.d.xquat[self.m.body(name).id]
        return math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))

    # --- IK ------------------------------------------------------------------------------
    def closing_target(self, pos, yaw):
        """Face normal (xy) of a cube with this yaw that is nearest to the radial direction."""
        radial = math.atan2(pos[1], pos[0] - PAN_AXIS[0])
        k = round((radial - yaw) / (math.pi / 2))
        ang = yaw + k * math.pi / 2
        return np.array([math.cos(ang), math.sin(ang), 0.0])

    def ik(self, target, q0, close_dir=None, w_app=W_APPROACH, w_close=W_CLOSE, iters=IK_ITERS,
           seed_pan=False):
        m, s = self.m, self.scratch
        s.qpos[:] = self.d.qpos
        q = np.clip(np.array(q0, float), self.lo, self.hi)
        if seed_pan:  # analytic pan seed: shoulder_pan axis is world -z through PAN_AXIS
            q[0] = np.clip(-math.atan2(target[1], target[0] - PAN_AXIS[0]), self.lo[0], self.hi[0])
        jp = np.zeros((3, m.nv))
        jr = np.zeros((3, m.nv))
        err = np.inf
        for _ in range(iters):
            s.qpos[self.qadr] = q
            mujoco.mj_kinematics(m, s)
            mujoco.mj_comPos(m, s)
            xm = s.site_xmat[self.site].reshape(3, 3)
            e_p = target - s.site_xpos[self.site]
            app = -xm[:, 2]
            mujoco.mj_jacSite(m, s, jp, jr, self.site)
            Jp, Jr = jp[:, self.dadr], jr[:, self.dadr]
            # d(axis)/dt = omega x axis = -[axis]x omega  -> rows for each weighted axis task
            rows, errs = [Jp], [e_p]
            rows.append(w_app * -skew(app) @ Jr)
            errs.append(w_app * (np.array([0.0, 0.0, -1.0]) - app))
            if close_dir is not None:
                cx = xm[:, 0]
                # the cube is symmetric under 180 deg about z: use the nearer sign
                tgt = close_dir if cx @ close_dir >= 0 else -close_dir
                # only ask for roll: project the target onto the plane normal to the approach
                tgt = tgt - (tgt @ app) * app
                tgt = tgt / max(np.linalg.norm(tgt), 1e-9)
                rows.append(w_close * -skew(cx) @ Jr)
                errs.append(w_close * (tgt - cx))
            J = np.vstack(rows)
            e = np.concatenate(errs)
            err = np.linalg.norm(e_p)
            if err < 1e-5 and np.linalg.norm(e[3:]) < 1e-5:
                break
            dq = np.linalg.solve(J.T @ J + IK_DAMP * np.eye(5), J.T @ e)
            # joints at a limit that would be pushed further are frozen, then re-solve
            stuck = ((q <= self.lo + 1e-6) & (dq < 0)) | ((q >= self.hi - 1e-6) & (dq > 0))
            if stuck.any():
                Jf = J * ~stuck
                dq = np.linalg.solve(Jf.T @ Jf + IK_DAMP * np.eye(5), Jf.T @ e)
            dq = np.clip(dq, -IK_STEP, IK_STEP)
            q = np.clip(q + dq, self.lo, self.hi)
        s.qpos[self.qadr] = q
        mujoco.mj_kinematics(m, s)
        xm = s.site_xmat[self.site].reshape(3, 3)
        tilt = math.degrees(math.acos(np.clip(xm[2, 2], -1, 1)))  # approach vs -z
        return q, float(np.linalg.norm(target - s.site_xpos[self.site])), tilt

    # --- motion --------------------------------------------------------------------------
    def step_for(self, seconds):
        for _ in range(int(round(seconds / self.m.opt.timestep))):
            mujoco.mj_step(self.m, self.d)

    def ramp_arm(self, q_to, seconds, grip=None):
        q_from = self.d.ctrl[self.act].copy()
        g_from = self.d.ctrl[self.grip_act]
        n = max(1, int(round(seconds / self.m.opt.timestep)))
        for i in range(1, n + 1):
            a = i / n
            a = a * a * (3 - 2 * a)  # smoothstep
            self.d.ctrl[self.act] = q_from + a * (q_to - q_from)
            if grip is not None:
                self.d.ctrl[self.grip_act] = g_from + a * (grip - g_from)
            mujoco.mj_step(self.m, self.d)

    def move_line(self, p_from, p_to, seconds, q0, close_dir, waypoints=8, **kw):
        """Cartesian straight line for grasp_center, IK per waypoint; returns final q."""
        q = q0
        worst = 0.0
        for i in range(1, waypoints + 1):
            p = p_from + (p_to - p_from) * (i / waypoints)
            q, res, _ = self.ik(p, q, close_dir, **kw)
            worst = max(worst, res)
            self.ramp_arm(q, seconds / waypoints)
        return q, worst

    def site_pos(self):
        return self.d.site_xpos[self.site].copy()

    def pads_touch(self, cube):
        gid = self.m.geom(cube).id
        touching = set()
        for c in self.d.contact[: self.d.ncon]:
            if c.geom1 == gid and c.geom2 in self.pads:
                touching.add(c.geom2)
            elif c.geom2 == gid and c.geom1 in self.pads:
                touching.add(c.geom1)
        return touching

    def grasp(self, cube, log=None):
        """approach above, descend, close, lift; returns (q at lift, info dict)."""
        c = self.cube_pos(cube)
        yaw = self.cube_yaw(cube)
        cd = self.closing_target(c, yaw)
        above = c + [0, 0, APPROACH_H]
        q_above, r1, t1 = self.ik(above, HOME, cd, w_app=W_PRE, seed_pan=True)
        self.ramp_arm(q_above, 1.5, grip=GRIP_OPEN)
        self.step_for(0.2)
        q_down, r2 = self.move_line(self.site_pos(), c, 1.0, q_above, cd)
        self.step_for(0.3)
        self.ramp_arm(q_down, 0.4, grip=GRIP_CLOSE)
        self.step_for(0.6)
        q_up, r3 = self.move_line(c, c + [0, 0, LIFT_H], 1.0, q_down, cd, w_app=W_LIFT)
        info = dict(res_above=r1, tilt_above=t1, res_down=r2, res_up=r3,
                    grip_q=float(self.d.qpos[self.grip_q]))
        return q_up, info


def trial_positions(n, seed, region):
    rng = np.random.default_rng(seed)
    (rmin, rmax), amax = region
    out = []
    for _ in range(n):
        r = math.sqrt(rng.uniform(rmin ** 2, rmax ** 2))
        a = rng.uniform(-amax, amax)
        yaw = rng.uniform(-math.pi / 4, math.pi / 4)
        out.append((0.0388 + r * math.cos(a), r * math.sin(a), yaw))
    return out


def cmd_grasp(args):
    sim = Sim()
    cube = "cube_7"
    ok = 0
    t0 = time.perf_counter()
    sim_t = 0.0
    for i, (x, y, yaw) in enumerate(trial_positions(args.n, args.seed, REGION)):
        sim.reset()
        sim.park_cubes(cube)
        sim.set_cube(cube, x, y, yaw)
        sim.step_for(0.2)
        z0 = sim.cube_pos(cube)[2]
        _, info = sim.grasp(cube)
        sim.step_for(1.0)  # hold
        sim_t += sim.d.time
        p = sim.cube_pos(cube)
        lifted = p[2] - z0
        dist = np.linalg.norm(p - sim.site_pos())
        pads = len(sim.pads_touch(cube))
        success = lifted >= 0.07 and dist < 0.02 and pads == 2
        ok += success
        print(f"trial {i:2d} x={x:.3f} y={y:+.3f} yaw={math.degrees(yaw):+5.1f} "
              f"lift={lifted:.3f} d_site={dist:.4f} pads={pads} grip_q={info['grip_q']:.3f} "
              f"tilt_above={info['tilt_above']:.0f}deg res={info['res_above']:.4f}/"
              f"{info['res_down']:.4f}/{info['res_up']:.4f} {'OK' if success else 'FAIL'}")
    wall = time.perf_counter() - t0
    print(f"grasp success {ok}/{args.n} (sim {sim_t:.1f} s in {wall:.1f} s wall)")
    return ok


def cmd_place(args):
    sim = Sim()
    cube = "cube_7"
    ok = 0
    rng = np.random.default_rng(args.seed)
    for i, (x, y, yaw) in enumerate(trial_positions(args.n, args.seed, REGION)):
        slot = f"slot_{1 + i % 5}"
        s = sim.m.site(slot).id
        sim.reset()
        sim.park_cubes(cube)
        sim.set_cube(cube, x, y, yaw)
        sim.step_for(0.2)
        q_up, info = sim.grasp(cube)
        slot_p = sim.d.site_xpos[s].copy()
        place_c = slot_p + [0, 0, CUBE_HALF + 0.002]
        cd = sim.closing_target(place_c, 0.0)
        # carry: joint-space interpolation to the pose above the slot (a Cartesian line
        # across the workspace can swing the wrist through a roll flip and drop the cube)
        q, _, _ = sim.ik(place_c + [0, 0, LIFT_H], q_up, cd, w_app=W_LIFT, seed_pan=True)
        sim.ramp_arm(q, 1.5)
        sim.step_for(0.2)
        q, _ = sim.move_line(sim.site_pos(), place_c, 1.0, q, cd)
        sim.step_for(0.3)
        sim.ramp_arm(q, 0.4, grip=GRIP_OPEN)
        sim.step_for(0.4)
        q, _ = sim.move_line(sim.site_pos(), place_c + [0, 0, APPROACH_H], 0.8, q, cd)
        sim.step_for(0.5)
        p = sim.cube_pos(cube)
        err = float(np.linalg.norm(p[:2] - slot_p[:2]))
        resting = abs(p[2] - CUBE_HALF) < 0.002
        success = err < 0.01 and resting
        ok += success
        print(f"place {i:2d} from x={x:.3f} y={y:+.3f} yaw={math.degrees(yaw):+5.1f} -> {slot}: "
              f"xy err={err * 1000:.1f} mm z={p[2]:.4f} yaw_end={math.degrees(sim.cube_yaw(cube)):+.1f} "
              f"{'OK' if success else 'FAIL'}")
    print(f"place success {ok}/{args.n}")
    return ok


def cmd_reach(args):
    """Grid over the table: IK residual and gripper tilt at grasp height and at lift height."""
    sim = Sim()
    sim.reset()
    xs = np.arange(0.06, 0.42, 0.03)
    ys = np.arange(0.0, 0.33, 0.03)
    for h, w, label in ((0.0, W_APPROACH, "grasp (cube centre z=0.0125)"),
                        (APPROACH_H, W_PRE, "pre-grasp (+6 cm)"),
                        (LIFT_H, W_LIFT, "lift (+8 cm)")):
        print(f"\n{label}, w_app={w}: residual mm / tilt deg  (rows x, cols y)")
        print("   x\\y " + " ".join(f"{y:9.2f}" for y in ys))
        for x in xs:
            row = []
            for y in ys:
                p = np.array([x, y, CUBE_HALF + h])
                q, res, tilt = sim.ik(p, HOME, sim.closing_target(p, 0.0), w_app=w, seed_pan=True)
                row.append(f"{res * 1000:4.0f}/{tilt:3.0f}" if res < 0.05 else "    -    ")
            print(f"{x:6.2f} " + " ".join(row))


def cmd_bench(args):
    sim = Sim()
    sim.reset()
    sim.step_for(0.5)
    n = args.steps
    t0 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(sim.m, sim.d)
    dt = time.perf_counter() - t0
    print(f"load {sim.load_s * 1000:.0f} ms; nq={sim.m.nq} nv={sim.m.nv} ngeom={sim.m.ngeom} "
          f"ncon={sim.d.ncon}; {n} steps in {dt:.3f} s = {n / dt:.0f} steps/s "
          f"({n / dt * sim.m.opt.timestep:.0f}x real time)")


# reachable region used for the random trials: radius from the shoulder_pan axis and
# angle limit (rad); set from `reach` (see docs/sim-model.md)
REGION = ((0.12, 0.25), math.radians(70))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name in ("grasp", "place"):
        p = sub.add_parser(name)
        p.add_argument("--n", type=int, default=20 if name == "grasp" else 5)
        p.add_argument("--seed", type=int, default=1)
    sub.add_parser("reach")
    p = sub.add_parser("bench")
    p.add_argument("--steps", type=int, default=20000)
    args = ap.parse_args()
    {"grasp": cmd_grasp, "place": cmd_place, "reach": cmd_reach, "bench": cmd_bench}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main() and 0)
