"""Benchmark: batched torch ATACOM vs a straightforward NumPy per-environment implementation.

Problem: a 7-DoF arm driven by joint velocities (single integrator), 14 joint-limit
constraints and 24 distance constraints (6 link points x 4 obstacles: sphere, box, capsule,
plane; k = margin - d), so J_u is 38 x 45. Both implementations compute the same controller
(same slack, contraction and damped pseudo-inverse) from the same state, including the
forward kinematics, the constraint values and every Jacobian.

Measured: the latency of one step at batch 1 and the time of one step for 1024 and 4096
environments, side by side in the same run, on 2 torch threads (``--threads``); the torch steps are
also timed on one thread (``torch_step_1_thread``), which is robust to a busy second core, and
the same controller built with ``compile=True`` (torch.compile of the whole step) is timed beside
the eager one (``torch_compiled_step``; its first call per batch size compiles, recorded apart). The
1-minute load average before and after is recorded: other work on the machine inflates the
2-thread numbers most. The NumPy baseline loops over the environments
with an SVD per step, as the reference code does. Prints one JSON document, writes
benchmarks/results/atacom.json and atacom.png (or ``--output``).

    python -m benchmarks.atacom [--quick]
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from benchmarks import _common
from redsdf._atomic import save_png
from redsdf.constraints import ATACOM, ControlAffine, FieldConstraint, JointLimits
from redsdf.fields import Box, Capsule, Plane, Sphere

THREADS = 2

# -- the arm: joint axes alternate z / y in the parent frame, offsets along z (metres) -------
AXES = np.array([[0, 0, 1], [0, 1, 0], [0, 0, 1], [0, -1, 0], [0, 0, 1], [0, 1, 0], [0, 0, 1]], dtype=float)
OFFSETS = np.array([[0, 0, 0.333], [0, 0, 0.0], [0, 0, 0.316], [0.0825, 0, 0.0],
                    [-0.0825, 0, 0.384], [0, 0, 0.0], [0.088, 0, 0.107]], dtype=float)
# collision points: (link index, point in that link's frame)
POINT_LINKS = [2, 3, 4, 5, 6, 6]
POINT_LOCAL = np.array([[0, 0, 0.15], [0, 0, 0.0], [0, 0, 0.2], [0, 0, 0.0], [0, 0, 0.05], [0, 0, 0.15]], dtype=float)
LOWER = np.array([-2.9, -1.76, -2.9, -3.07, -2.9, -0.02, -2.9])
UPPER = np.array([2.9, 1.76, 2.9, -0.07, 2.9, 3.75, 2.9])
Q0 = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])
MARGIN = 0.05
SPHERE = dict(center=(0.5, 0.3, 0.5), radius=0.1)
BOX = dict(center=(0.4, -0.45, 0.3), half_extents=(0.1, 0.1, 0.3))
CAPSULE = dict(a=(-0.4, 0.4, 0.2), b=(-0.4, 0.4, 0.9), radius=0.08)
PLANE = dict(normal=(0.0, 0.0, 1.0), offset=0.0)
CONTRACTION, DAMPING, SLACK_BETA, SLACK_TOL = 10.0, 1e-3, 1.0, 1e-5


def skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


# -- torch implementation ---------------------------------------------------------------------
class ArmPoints:
    """Batched FK of the collision points ``(B, 6, 3)`` and their Jacobian ``(B, 6, 3, 7)``.

    Joint axes are coordinate axes of the parent frame, so a joint rotation mixes two columns
    of the frame; the columns are kept as separate ``(B, 3)`` tensors (cheaper than batched
    3x3 products for many tiny matrices). ∂p/∂q_j = ω_j × (p - o_j) for the joints before p.
    """

    def __init__(self, dtype: torch.dtype):
        self.axis = [int(np.flatnonzero(a)[0]) for a in AXES]
        self.sign = [float(a[i]) for a, i in zip(AXES, self.axis)]
        self.offsets = [[(c, float(v)) for c, v in enumerate(off) if v] for off in OFFSETS]
        self.local = [[(c, float(v)) for c, v in enumerate(loc) if v] for loc in POINT_LOCAL]
        self.links = torch.tensor(POINT_LINKS)
        # mask[p, j]: joint j moves point p
        self.mask = (torch.arange(7)[None, :] <= self.links[:, None]).to(dtype)

    def __call__(self, q: torch.Tensor):
        sin, cos = torch.sin(q), torch.cos(q)
        eye = torch.eye(3, dtype=q.dtype)
        cols = [eye[c].expand(q.shape[0], 3) for c in range(3)]
        o = q.new_zeros(q.shape[0], 3)
        origins, axes, frames = [], [], []
        for j in range(7):
            for c, v in self.offsets[j]:
                o = o + v * cols[c]
            i = self.axis[j]
            a, b = (i + 1) % 3, (i + 2) % 3
            s, c_ = self.sign[j] * sin[:, j:j + 1], cos[:, j:j + 1]
            cols[a], cols[b] = c_ * cols[a] + s * cols[b], c_ * cols[b] - s * cols[a]
            origins.append(o)
            axes.append(self.sign[j] * cols[i])
            frames.append(list(cols))
        pts = []
        for link, local in zip(POINT_LINKS, self.local):
            p = origins[link]
            for c, v in local:
                p = p + v * frames[link][c]
            pts.append(p)
        pts = torch.stack(pts, 1)  # (B, P, 3)
        lever = pts[:, :, None] - torch.stack(origins, 1)[:, None]  # (B, P, 7, 3)
        jac = torch.linalg.cross(torch.stack(axes, 1)[:, None], lever) * self.mask[..., None]
        return pts[:, :, None], jac.transpose(-1, -2)[:, :, None]  # (B, 6, 1, 3), (B, 6, 1, 3, 7)


def build_torch(dtype: torch.dtype, compile: bool = False) -> ATACOM:
    arm = ArmPoints(dtype)
    fields = [Sphere(**SPHERE), Box(**BOX), Capsule(**CAPSULE), Plane(**PLANE)]
    distance = FieldConstraint(fields, lambda q: arm(q)[0], MARGIN, groups=6, state_dim=7, points_jacobian=arm)
    constraints = [JointLimits(LOWER, UPPER), distance]
    return ATACOM(constraints, ControlAffine.single_integrator(7), contraction=CONTRACTION, damping=DAMPING,
                  slack="exp", compile=compile).to(dtype)


# -- NumPy per-environment implementation (the reference code's structure) ---------------------
class NumpyATACOM:
    """One environment at a time: FK, analytic distances and gradients, J_u, SVD, smooth basis."""

    def __init__(self):
        self.k = np.stack([skew(a) for a in AXES])
        self.k2 = self.k @ self.k
        self.sphere_c, self.sphere_r = np.array(SPHERE["center"]), SPHERE["radius"]
        self.box_c, self.box_h = np.array(BOX["center"]), np.array(BOX["half_extents"])
        self.cap_a, self.cap_b, self.cap_r = np.array(CAPSULE["a"]), np.array(CAPSULE["b"]), CAPSULE["radius"]
        self.plane_n, self.plane_o = np.array(PLANE["normal"]), PLANE["offset"]
        self.reference = np.vstack([np.eye(7), np.zeros((38, 7))])

    def points(self, q):
        w, o = np.eye(3), np.zeros(3)
        frames, origins = [], []
        for i in range(7):
            o = o + w @ OFFSETS[i]
            w = w @ (np.eye(3) + np.sin(q[i]) * self.k[i] + (1 - np.cos(q[i])) * self.k2[i])
            frames.append(w)
            origins.append(o)
        pts = np.empty((6, 3))
        jac = np.zeros((6, 3, 7))
        for p, (link, local) in enumerate(zip(POINT_LINKS, POINT_LOCAL)):
            pts[p] = origins[link] + frames[link] @ local
            for j in range(link + 1):
                jac[p, :, j] = np.cross(frames[j] @ AXES[j], pts[p] - origins[j])
        return pts, jac

    def distances(self, x):
        """Distances (4,) and gradients (4, 3) of one point to the four obstacles."""
        d, g = np.empty(4), np.empty((4, 3))
        v = x - self.sphere_c
        n = np.linalg.norm(v)
        d[0], g[0] = n - self.sphere_r, v / n
        local = x - self.box_c
        excess = np.abs(local) - self.box_h
        outside = np.maximum(excess, 0.0)
        no = np.linalg.norm(outside)
        if no > 0:
            d[1], g[1] = no, np.sign(local) * outside / no
        else:
            i = int(np.argmax(excess))
            d[1], g[1] = excess[i], np.sign(local[i]) * np.eye(3)[i]
        ab = self.cap_b - self.cap_a
        t = np.clip((x - self.cap_a) @ ab / (ab @ ab), 0.0, 1.0)
        v = x - (self.cap_a + t * ab)
        n = np.linalg.norm(v)
        d[2], g[2] = n - self.cap_r, v / n
        d[3], g[3] = x @ self.plane_n - self.plane_o, self.plane_n
        return d, g

    def constraints(self, q):
        pts, jac_p = self.points(q)
        k = np.empty(38)
        jac = np.zeros((38, 7))
        k[:7], k[7:14] = q - UPPER, LOWER - q
        jac[:7], jac[7:14] = np.eye(7), -np.eye(7)
        for p in range(6):
            d, g = self.distances(pts[p])
            for f in range(4):
                row = 14 + f * 6 + p
                k[row] = MARGIN - d[f]
                jac[row] = -g[f] @ jac_p[p]
        return k, jac

    def step(self, q, a):
        k, jac = self.constraints(q)
        mu = np.maximum(-k, SLACK_TOL)
        gain = np.clip(np.expm1(SLACK_BETA * mu), SLACK_TOL, 1 / SLACK_TOL)
        jac_u = np.hstack([jac, np.diag(gain)])
        u_svd, sv, vt = np.linalg.svd(jac_u)
        pinv = vt[: len(sv)].T @ np.diag(sv / (sv**2 + DAMPING**2)) @ u_svd.T
        null = vt[len(sv):].T
        projected = null @ (null.T @ self.reference)
        basis, r = np.linalg.qr(projected)
        basis = basis * np.sign(np.diag(r))
        xi = -pinv @ (CONTRACTION * (k + mu)) + basis @ a
        return xi[:7], basis, pinv

    def batch_step(self, q, a):
        return np.stack([self.step(qi, ai)[0] for qi, ai in zip(q, a)])


# -- timing -----------------------------------------------------------------------------------
def timed(fn, repeats: int, warmup: int) -> list[float]:
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def summary(samples: list[float]) -> dict:
    ms = [1e3 * s for s in samples]
    return {"median_ms": statistics.median(ms), "min_ms": min(ms), "repeats": len(ms)}


def states(batch: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.clip(Q0 + 0.3 * rng.standard_normal((batch, 7)), LOWER + 0.05, UPPER - 0.05)


def main(argv: list[str] | None = None) -> int:
    parser = _common.parser(__doc__, "atacom", THREADS)
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run)")
    args = parser.parse_args(argv)
    json_path, png_path = _common.output_paths(args.output)
    _common.pin_threads(args.threads)
    load_before = os.getloadavg()
    dtype = torch.float32
    atacom = build_torch(dtype)
    compiled = build_torch(dtype, compile=True)
    compile_seconds = {}
    ref = NumpyATACOM()
    reps1 = 200 if args.quick else 2000
    batches = [1024, 4096]

    # agreement of the two implementations on the same states (float64 torch, a=random)
    q_check = states(64, 1)
    a_check = np.random.default_rng(2).standard_normal((64, 7))
    atacom64 = build_torch(torch.float64)
    s64, a64 = torch.tensor(q_check), torch.tensor(a_check)
    with torch.no_grad():
        _, info = atacom64.control(s64, a64)
        basis = atacom64.tangent_basis(s64)
        jac_u = atacom64.jacobian_u(s64)
    safe_np = np.stack([ref.step(q, np.zeros(7))[0] for q in q_check])
    proj_np = np.stack([ref.step(q, np.zeros(7))[1] for q in q_check])
    proj_diff = np.abs(basis.numpy() @ basis.numpy().transpose(0, 2, 1) - proj_np @ proj_np.transpose(0, 2, 1)).max()
    agreement = {
        "u_safe_max_abs_diff": float(np.abs(info.u_safe.numpy() - safe_np).max()),
        "null_space_projector_max_abs_diff": float(proj_diff),
        "torch_JuBu_max_abs": float((jac_u @ basis).abs().max()),
        "active_constraints_in_check_states": int((info.k > -0.1).sum()),
    }

    # batch 1 latency, including constraint evaluation and Jacobians
    s1 = torch.tensor(states(1, 3), dtype=dtype)
    a1 = torch.randn(1, 7, dtype=dtype)
    q1, an1 = s1[0].double().numpy(), a1[0].double().numpy()
    with torch.no_grad():
        ours1 = timed(lambda: atacom(s1, a1), reps1, 200)
        t0 = time.perf_counter()
        compiled(s1, a1)
        compile_seconds["batch_1"] = time.perf_counter() - t0
        compiled1 = timed(lambda: compiled(s1, a1), reps1, 200)
        eval1 = timed(lambda: atacom.constraints.evaluate(s1), reps1, 200)
    numpy1 = timed(lambda: ref.step(q1, an1), reps1, 50)
    numpy_eval1 = timed(lambda: ref.constraints(q1), reps1, 50)
    results = {
        "batch_1": {
            "torch_step": summary(ours1),
            "torch_compiled_step": summary(compiled1),
            "torch_constraint_eval_only": summary(eval1),
            "numpy_step": summary(numpy1),
            "numpy_constraint_eval_only": summary(numpy_eval1),
        }
    }
    inputs = {1: (s1, a1)}
    for batch in batches:
        sb = torch.tensor(states(batch, 4), dtype=dtype)
        ab = torch.randn(batch, 7, dtype=dtype)
        inputs[batch] = (sb, ab)
        with torch.no_grad():
            ours = timed(lambda: atacom(sb, ab), 5 if args.quick else 30, 3)
            t0 = time.perf_counter()
            compiled(sb, ab)
            compile_seconds[f"batch_{batch}"] = time.perf_counter() - t0
            ours_compiled = timed(lambda: compiled(sb, ab), 5 if args.quick else 30, 3)
        qn, an = sb.double().numpy(), ab.double().numpy()
        nump = timed(lambda: ref.batch_step(qn, an), 1 if args.quick else 2, 0)
        results[f"batch_{batch}"] = {
            "torch_step": summary(ours),
            "torch_compiled_step": summary(ours_compiled),
            "numpy_step": summary(nump),
            "torch_env_steps_per_s": batch / statistics.median(ours),
            "torch_compiled_env_steps_per_s": batch / statistics.median(ours_compiled),
            "numpy_env_steps_per_s": batch / statistics.median(nump),
        }
    # supplementary: the same torch steps on one thread (robust to a busy second core)
    torch.set_num_threads(1)
    for batch, (sb, ab) in inputs.items():
        reps = reps1 if batch == 1 else (5 if args.quick else 30)
        with torch.no_grad():
            results[f"batch_{batch}"]["torch_step_1_thread"] = summary(timed(lambda: atacom(sb, ab), reps, 3))
            results[f"batch_{batch}"]["torch_compiled_step_1_thread"] = summary(
                timed(lambda: compiled(sb, ab), reps, 3))
    torch.set_num_threads(args.threads)

    report = {
        "benchmark": "atacom",
        "problem": {
            "robot": "7-DoF arm, single integrator (joint velocities)",
            "joint_limit_constraints": 14,
            "distance_constraints": 24,
            "J_u_shape": list(jac_u.shape[1:]),
            "obstacles": ["sphere", "box", "capsule", "plane"],
            "link_points": 6,
        },
        "settings": {
            "torch_threads": torch.get_num_threads(),
            "torch_threads_note": "torch_threads for every number except *_1_thread",
            "torch_input_dtype": str(dtype),
            "torch_solve_dtype": str(atacom.solve_dtype),
            "numpy": "per-environment loop, float64, SVD pseudo-inverse and null space, QR smooth basis",
            "contraction": CONTRACTION, "damping": DAMPING, "slack": "exp", "slack_beta": SLACK_BETA,
            "quick": args.quick,
            "compiled": "ATACOM(..., compile=True): torch.compile (inductor, static shapes) of the whole step",
            "compile_seconds_first_call": compile_seconds,
        },
        "machine": {"loadavg_1min_before": load_before[0], "loadavg_1min_after": os.getloadavg()[0]},
        "agreement": agreement,
        "results": results,
        "speedup_vs_numpy": {
            key: val["numpy_step"]["median_ms"] / val["torch_step"]["median_ms"] for key, val in results.items()
        },
        "speedup_compiled_vs_numpy": {
            key: val["numpy_step"]["median_ms"] / val["torch_compiled_step"]["median_ms"]
            for key, val in results.items()
        },
    }
    plot(report, png_path)
    _common.write_json(json_path, report)
    return 0


def plot(report: dict, path: Path) -> None:
    plt = _common.pyplot()
    res = report["results"]
    keys = list(res)
    batches = [int(k.split("_")[1]) for k in keys]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    for impl, color in (("torch", "tab:blue"), ("torch_compiled", "tab:green"), ("numpy", "tab:orange")):
        ms = [res[k][f"{impl}_step"]["median_ms"] for k in keys]
        ax1.plot(batches, ms, "o-", color=color, label=f"{impl} (median)")
        ax2.plot(batches, [b / (m / 1e3) for b, m in zip(batches, ms)], "o-", color=color, label=impl)
        for b, m in zip(batches, ms):
            ax1.annotate(f"{m:.3g}", (b, m), textcoords="offset points", xytext=(4, 4), fontsize=8)
    for impl, color in (("torch", "tab:blue"), ("torch_compiled", "tab:green")):
        one = [res[k][f"{impl}_step_1_thread"]["median_ms"] for k in keys]
        ax1.plot(batches, one, "s--", color=color, alpha=0.5, label=f"{impl}, 1 thread")
        ax2.plot(batches, [b / (m / 1e3) for b, m in zip(batches, one)], "s--", color=color, alpha=0.5,
                 label=f"{impl}, 1 thread")
    for ax, label in ((ax1, "time per step (ms)"), (ax2, "environment steps / s")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("batch (environments)")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    shape = report["problem"]["J_u_shape"]
    fig.suptitle(f"ATACOM step, 7-DoF arm, J_u {shape[0]}x{shape[1]}, {report['settings']['torch_threads']} threads")
    fig.tight_layout()
    save_png(fig, path, dpi=110)


if __name__ == "__main__":
    _common.run(main)
