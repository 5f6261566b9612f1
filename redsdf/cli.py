"""The `redsdf` command line: generate | train | eval | bench | show.

Heavy imports happen inside each command, so `redsdf --help` is instant and only `train`
imports Lightning. Problems the user can fix print one line and exit with status 2.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import warnings

from redsdf.errors import RedsdfError


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    return f"redsdf: warning: {message}\n"


def _robot_from_args(args):
    from redsdf.kinematics import Robot, load_robot
    if args.robot and args.urdf:
        raise RedsdfError("give either --robot NAME or --urdf PATH, not both")
    return load_robot(args.robot) if args.robot else Robot.from_urdf(args.urdf)


def cmd_generate(args) -> int:
    from redsdf._atomic import check_output_path
    from redsdf.data.dataset import write_dataset
    from redsdf.data.sampling import SamplingConfig

    check_output_path(args.output)
    counts = {k: getattr(args, k) for k in ("surface", "near", "mid", "far") if getattr(args, k) is not None}
    ranges = dict(near_sigma=args.near_sigma, mid_max=args.mid_max, far_radius=args.far_radius, seed=args.seed)
    if args.robot or args.urdf:
        import torch
        from redsdf.data.articulated import generate_robot_dataset, sample_free_configurations
        from redsdf.data.sampling import ROBOT_SAMPLING
        if args.mesh:
            raise RedsdfError("give a mesh or --robot/--urdf, not both")
        robot = _robot_from_args(args)
        if args.motion:
            from redsdf.kinematics import human_motion
            configs = human_motion(args.motion, args.configs, seed=args.seed, robot=robot).to(torch.float64)
        else:
            configs = sample_free_configurations(robot, args.configs, seed=args.seed, progress=not args.quiet)
        sampling = SamplingConfig(**{**ROBOT_SAMPLING.as_dict(), **counts, **ranges})
        data = generate_robot_dataset(robot, configs, sampling, source=args.robot or args.urdf, progress=not args.quiet)
        what = f"{len(configs)} configurations of {robot.name}"
    else:
        from redsdf.data.generate import generate_mesh_dataset
        from redsdf.data.meshes import load_mesh
        if not args.mesh:
            raise RedsdfError("nothing to generate from: give a mesh (or builtin:table), or --robot NAME / --urdf PATH")
        if args.motion:
            raise RedsdfError("--motion needs --robot human (or another --robot/--urdf)")
        mesh = load_mesh(args.mesh)
        data = generate_mesh_dataset(mesh, SamplingConfig(**{**SamplingConfig().as_dict(), **counts, **ranges}),
                                     source=args.mesh, progress=not args.quiet)
        what = args.mesh
    write_dataset(args.output, data)
    print(f"wrote {len(data)} labelled points of {what} to {args.output}")
    return 0


def cmd_train(args) -> int:
    from redsdf.training.config import TrainConfig
    from redsdf.training.fit import train_field
    from redsdf.training.losses import LossWeights

    devices = int(args.devices) if str(args.devices).isdigit() else args.devices
    config = TrainConfig(model=args.model, max_minutes=args.max_minutes, epochs=args.epochs, batch_size=args.batch_size, lr=args.lr,
                         seed=args.seed, hidden=args.hidden, layers=args.layers,
                         fourier_frequencies=args.fourier_frequencies, far_field=args.far_field,
                         kinematics=not args.no_kinematics, link_hidden=args.link_hidden,
                         link_layers=args.link_layers,
                         grid_levels=args.grid_levels, grid_max_resolution=args.grid_max_resolution,
                         grid_features=args.grid_features,
                         val_fraction=args.val_fraction, patience=args.patience,
                         alpha_min=args.alpha_min, rho_min=args.rho_min, rho_max=args.rho_max,
                         loss=LossWeights(args.distance_weight, args.normal_weight, args.rho_weight,
                                          args.overestimate_weight),
                         accelerator=args.accelerator, devices=devices, strategy=args.strategy,
                         num_nodes=args.num_nodes, threads=args.threads)
    meta = train_field(args.data, args.output, config, run_dir=args.run_dir, resume=args.resume,
                       progress=not args.quiet)
    best = meta["train"]["best_val_mae_mm"]
    print(f"wrote {args.output}: {meta['train']['steps']} steps, validation MAE "
          f"{'n/a' if best is None else f'{best:.3f} mm'}")
    return 0


def cmd_eval(args) -> int:
    from redsdf.fields.io import load_field

    field = load_field(args.field)
    if args.robot or args.urdf:
        from redsdf.data.articulated import sample_free_configurations
        from redsdf.evaluation.shells import evaluate_articulated
        if args.plot:
            raise RedsdfError("--plot is for rigid meshes: drop it when evaluating a robot field")
        robot = _robot_from_args(args)
        if field.q_dim != robot.num_joints:
            raise RedsdfError(f"the field takes {field.q_dim} joints but '{robot.name}' has {robot.num_joints}: "
                              "evaluate it on the robot it was trained on")
        configs = sample_free_configurations(robot, args.configs, seed=args.seed)
        metrics = evaluate_articulated(field, robot, configs, n_per_shell=args.points, seed=args.seed)
    else:
        from redsdf.data.meshes import load_mesh
        from redsdf.evaluation.shells import evaluate_field
        if not args.mesh:
            raise RedsdfError("evaluate against what? give --mesh MESH, or --robot NAME / --urdf PATH")
        if field.q_dim:
            raise RedsdfError(f"this field is articulated ({field.q_dim} joints): evaluate it with --robot or --urdf")
        mesh = load_mesh(args.mesh)
        metrics = evaluate_field(field, mesh, n_per_shell=args.points, seed=args.seed)
    if args.plot:
        from redsdf.evaluation.plot import plot_slice
        plot_slice(field, mesh, args.plot, normal_axis=args.slice_axis, at=args.slice_at)
    if args.json:
        print(json.dumps(metrics))
    else:
        print(f"{'shell':<8}{'n':>8}{'MAE mm':>10}{'p95 mm':>10}{'max mm':>10}{'over 1 cm':>11}")
        for name, m in metrics.items():
            print(f"{name:<8}{m['n']:>8}{m['mae_mm']:>10.3f}{m['p95_mm']:>10.3f}{m['max_mm']:>10.2f}{m['over_1cm_frac']:>11.4f}")
        if args.plot:
            print(f"wrote {args.plot}")
    return 0


def cmd_bench_extrapolation(args) -> int:
    from redsdf.evaluation.extrapolation import BenchSettings, markdown_table, parse_objects, run_extrapolation

    objects = parse_objects(args.objects)
    if args.quick:
        settings = BenchSettings.quick_run(objects, args.minutes, args.threads)
    else:
        minutes = BenchSettings.minutes if args.minutes is None else args.minutes
        settings = BenchSettings(objects=objects, minutes=minutes, threads=args.threads)
    results = run_extrapolation(settings, args.output_dir)
    if args.json:
        print(json.dumps(results))
    else:
        print(markdown_table(results, settings), end="")
    return 0


def _names(text: str, check) -> list[str]:
    """The comma-separated names in ``text``, each checked by ``check`` (which raises on a bad one)."""
    names = [name.strip() for name in text.split(",") if name.strip()]
    if not names:
        raise RedsdfError(f"no name given in {text!r}: pass one or more, comma-separated")
    for name in names:
        check(name)
    return names


def _env_args(items: list[str]) -> dict:
    """``NAME=VALUE`` task constructor arguments; a value is read as JSON when it parses (numbers,
    booleans), else kept as a string (e.g. a field file)."""
    out = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name:
            raise RedsdfError(f"--env-arg takes NAME=VALUE, e.g. --env-arg human_margin=0.08; got {item!r}")
        try:
            out[name] = json.loads(text)
        except json.JSONDecodeError:
            out[name] = text
    return out


def cmd_bench_safe_rl(args) -> int:
    from redsdf.rl.algorithms import check_algorithm
    from redsdf.rl.bench import run_safe_rl, summary_table
    from redsdf.rl.tasks import check_task

    tasks, algos = _names(args.task, check_task), _names(args.algo, check_algorithm)
    env_kwargs = _env_args(args.env_arg)
    for task in tasks:
        for algo in algos:
            doc = run_safe_rl(task, algo, args.steps, args.seeds, args.quick, args.threads, args.output_dir,
                              fields=args.fields, env_kwargs=env_kwargs, compile_atacom=args.compile,
                              first_seed=args.first_seed, atacom_overrides=atacom_overrides(args))
            if args.json:
                print(json.dumps(doc), flush=True)
            else:
                print(summary_table(doc), end="", flush=True)
            if doc["interrupted"]:
                print(f"redsdf: interrupted: wrote what was logged to {doc['files']['json']}", file=sys.stderr)
                return 130
    return 0


def cmd_show(args) -> int:
    if args.path.endswith((".h5", ".hdf5")):
        from redsdf.data.dataset import read_dataset
        data = read_dataset(args.path)
        print(json.dumps({"points": len(data), "configs": len(data.configs), "q_dim": data.q_dim, **data.attrs}, indent=2))
    else:
        from redsdf.fields.io import read_field_file
        payload = read_field_file(args.path)
        print(json.dumps({"class": payload["class"], "config": payload["config"], "metadata": payload["metadata"]}, indent=2))
    return 0


def build_parser() -> argparse.ArgumentParser:
    from redsdf.data.sampling import ROBOT_SAMPLING as R
    from redsdf.data.sampling import SamplingConfig as S
    from redsdf.training.config import TrainConfig
    from redsdf.training.losses import LossWeights
    from redsdf.training.models import MODELS

    parser = argparse.ArgumentParser(prog="redsdf", description="Regularized deep signed distance fields for safe robot learning.")
    sub = parser.add_subparsers(dest="command", required=True)

    g = sub.add_parser("generate", help="sample and exactly label points around a mesh, write HDF5")
    g.add_argument("mesh", nargs="?", help="mesh file (anything trimesh reads) or builtin:table / builtin:shelf")
    g.add_argument("--robot", help="a named robot model instead of a mesh: panda, panda_arm, tiago, iiwa, human")
    g.add_argument("--urdf", help="any robot URDF instead of a mesh")
    g.add_argument("--configs", type=int, default=1000, help="configurations of the robot (default 1000)")
    g.add_argument("--motion", help="take the configurations from a generated human motion (walk, reach, handover, bend, random)")
    g.add_argument("-o", "--output", required=True, help="dataset file to write (.h5)")
    g.add_argument("--surface", type=int, default=None, help=f"points on the surface (default {S.surface}; per configuration for robots: {R.surface})")
    g.add_argument("--near", type=int, default=None,
                   help=f"points offset along the normal by N(0, near-sigma) (default {S.near}; robots {R.near})")
    g.add_argument("--mid", type=int, default=None,
                   help=f"points near-sigma .. mid-max off the surface, and in the grown box (default {S.mid}; robots {R.mid})")
    g.add_argument("--far", type=int, default=None, help=f"points in the far shell (default {S.far}; robots {R.far})")
    g.add_argument("--near-sigma", type=float, default=S.near_sigma, help=f"std of near offsets, m (default {S.near_sigma})")
    g.add_argument("--mid-max", type=float, default=S.mid_max, help=f"largest mid offset, m (default {S.mid_max})")
    g.add_argument("--far-radius", type=float, default=S.far_radius,
                   help=f"the far shell reaches this far beyond the bounding sphere, m (default {S.far_radius})")
    g.add_argument("--seed", type=int, default=S.seed)
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    g.set_defaults(func=cmd_generate)

    t = sub.add_parser("train", help="train a field (ReDSDF or a baseline) on a dataset (Lightning)")
    t.add_argument("data", help="dataset written by `redsdf generate`")
    t.add_argument("--model", choices=list(MODELS), default=TrainConfig.model,
                   help="redsdf (default), or a baseline: deepsdf, ecomann")
    t.add_argument("-o", "--output", required=True, help="field file to write (.pt)")
    t.add_argument("--max-minutes", type=float, default=TrainConfig.max_minutes, help=f"training time budget (default {TrainConfig.max_minutes})")
    t.add_argument("--epochs", type=int, default=None, help="epoch budget (an epoch = one pass worth of batches)")
    t.add_argument("--resume", action="store_true", help="continue from the run folder's last checkpoint")
    t.add_argument("--run-dir", default=None, help="checkpoints and logs (default: OUTPUT_STEM_run next to the output)")
    t.add_argument("--seed", type=int, default=TrainConfig.seed)
    t.add_argument("--batch-size", type=int, default=TrainConfig.batch_size)
    t.add_argument("--lr", type=float, default=None, help=f"learning rate (default per model: {_model_defaults('lr')})")
    t.add_argument("--hidden", type=int, default=None, help=f"trunk width (default per model: {_model_defaults('hidden')})")
    t.add_argument("--layers", type=int, default=None, help=f"trunk depth (default per model: {_model_defaults('layers')})")
    t.add_argument("--fourier-frequencies", type=int, default=TrainConfig.fourier_frequencies,
                   help=f"octaves of Fourier features (default {TrainConfig.fourier_frequencies})")
    t.add_argument("--grid-levels", type=int, default=TrainConfig.grid_levels,
                   help=f"levels of multi-resolution feature grids, 0 = plain MLP (default {TrainConfig.grid_levels})")
    t.add_argument("--grid-max-resolution", type=int, default=TrainConfig.grid_max_resolution,
                   help=f"cells along the longest side at the finest grid level (default {TrainConfig.grid_max_resolution})")
    t.add_argument("--grid-features", type=int, default=TrainConfig.grid_features, help="values per grid vertex")
    t.add_argument("--far-field", choices=["auto", "box", "sphere", "point", "links"], default=TrainConfig.far_field,
                   help="far prior: auto (default: links for robot datasets, box otherwise), box (conservative), sphere (||x-c||-r), point (the paper's ||x-c||), links (posed link boxes)")
    t.add_argument("--no-kinematics", action="store_true",
                   help="robot datasets: one network fed the raw q instead of one network per link on the point in its frame")
    t.add_argument("--link-hidden", type=int, default=TrainConfig.link_hidden,
                   help=f"robot datasets: width of each link's network (default {TrainConfig.link_hidden})")
    t.add_argument("--link-layers", type=int, default=TrainConfig.link_layers,
                   help=f"robot datasets: depth of each link's network (default {TrainConfig.link_layers})")
    t.add_argument("--alpha-min", type=float, default=TrainConfig.alpha_min,
                   help=f"lower bound of the gate sharpness α, per bounding radius (default {TrainConfig.alpha_min})")
    t.add_argument("--rho-min", type=float, default=TrainConfig.rho_min,
                   help=f"lower bound of the gate radius ρ, in bounding radii (default {TrainConfig.rho_min})")
    t.add_argument("--rho-max", type=float, default=TrainConfig.rho_max,
                   help=f"upper bound of the gate radius ρ, in bounding radii (default {TrainConfig.rho_max})")
    t.add_argument("--val-fraction", type=float, default=TrainConfig.val_fraction)
    t.add_argument("--patience", type=int, default=TrainConfig.patience, help="early stopping: validations without improvement")
    t.add_argument("--distance-weight", type=float, default=LossWeights.distance_weight)
    t.add_argument("--normal-weight", type=float, default=LossWeights.normal_weight)
    t.add_argument("--rho-weight", type=float, default=LossWeights.rho_weight, help="γ on (ρ/r)²")
    t.add_argument("--overestimate-weight", type=float, default=LossWeights.overestimate_weight,
                   help="cost factor of overestimates more than 5 cm from the surface (default %(default)s)")
    t.add_argument("--accelerator", default="auto", help="Lightning accelerator (cpu, gpu, auto)")
    t.add_argument("--devices", default="auto", help="Lightning devices (e.g. 1, 4, auto)")
    t.add_argument("--strategy", default="auto", help="Lightning strategy (e.g. ddp)")
    t.add_argument("--num-nodes", type=int, default=1)
    t.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=cmd_train)

    e = sub.add_parser("eval", help="accuracy of a field against exact distances in four shells")
    e.add_argument("field", help="field file written by `redsdf train`")
    e.add_argument("--mesh", help="the object's mesh file or builtin:NAME")
    e.add_argument("--robot", help="evaluate a robot field on held-out random configurations of this named model")
    e.add_argument("--urdf", help="... or of this URDF")
    e.add_argument("--configs", type=int, default=200, help="held-out configurations (default 200)")
    e.add_argument("--json", action="store_true", help="print one JSON object {near, mid, far, beyond}")
    e.add_argument("--plot", default=None, help="write a slice plot (PNG) here")
    e.add_argument("--slice-axis", choices=["x", "y", "z"], default="y", help="normal of the slice plane (default y)")
    e.add_argument("--slice-at", type=float, default=None, help="coordinate of the slice plane, m (default: the centre)")
    e.add_argument("--points", type=int, default=20_000, help="test points per shell (default 20000)")
    e.add_argument("--seed", type=int, default=12345)
    e.set_defaults(func=cmd_eval)

    b = sub.add_parser("bench", help="benchmarks: each prints its results and writes them to --output-dir")
    benchmarks = b.add_subparsers(dest="benchmark", required=True, metavar="BENCHMARK")
    _add_bench_extrapolation(benchmarks)  # one _add_bench_NAME(benchmarks) per benchmark
    _add_bench_safe_rl(benchmarks)

    s = sub.add_parser("show", help="print the metadata of a dataset (.h5) or field file")
    s.add_argument("path")
    s.set_defaults(func=cmd_show)
    return parser


def _model_defaults(key: str) -> str:
    from redsdf.training.models import MODELS
    return ", ".join(f"{name} {spec.defaults[key]}" for name, spec in MODELS.items())


def _add_bench_extrapolation(benchmarks) -> None:
    """`redsdf bench extrapolation`: ReDSDF against the baselines, same data, same budget."""
    from redsdf.evaluation.extrapolation import OBJECTS, BenchSettings

    x = benchmarks.add_parser("extrapolation", help="ReDSDF vs DeepSDF and ECoMaNN: accuracy per shell, far from the data")
    x.add_argument("--objects", default=",".join(OBJECTS),
                   help=f"comma-separated builtin meshes and robots (default {','.join(OBJECTS)})")
    x.add_argument("--minutes", type=float, default=None,
                   help=f"training budget per model and object (default {BenchSettings.minutes:g}: 18 min of training for all four objects; --quick: 1/6)")
    x.add_argument("--quick", action="store_true", help="smoke run: tiny datasets, 10 s per model, 2000 test points per shell")
    x.add_argument("--threads", type=int, default=BenchSettings.threads, help="torch CPU threads (default %(default)s)")
    x.add_argument("--json", action="store_true", help="print the JSON document instead of the Markdown table")
    x.add_argument("--output-dir", default="benchmarks/results",
                   help="folder for extrapolation.json, .md and .png (must exist; default %(default)s)")
    x.set_defaults(func=cmd_bench_extrapolation)


def add_atacom_override_options(parser: argparse.ArgumentParser) -> None:
    """``--action-scale``, ``--human-slack-beta``, ``--shield`` and ``--shield-choice``: atacom-sac's
    replacements of ``atacom_settings``."""
    parser.add_argument("--action-scale", type=float, default=None,
                        help="atacom-sac: tangent speed of a unit action, rad/s or m/s (default: the task's)")
    parser.add_argument("--human-slack-beta", type=float, default=None,
                        help="atacom-sac on hri: β (1/m) of the human rows' slack (default: HUMAN_SLACK_BETA, atacom_settings('hri')'s)")
    parser.add_argument("--shield", action="store_true", default=None,
                        help="atacom-sac on hri: a backup shield that checks each control against the human's "
                             "predicted motion (constant velocity, 0.6 s) and steps aside in time")
    parser.add_argument("--shield-choice", default=None,
                        help="atacom-sac on hri with --shield: which safe backup is sent, nearest (to ATACOM's "
                             "control) or safest (default: BackupShield's)")


def atacom_overrides(args: argparse.Namespace) -> dict[str, float | bool]:
    """The ATACOM settings given by :func:`add_atacom_override_options`' options."""
    from redsdf.envs import ATACOM_OVERRIDES

    return {name: getattr(args, name) for name in ATACOM_OVERRIDES if getattr(args, name) is not None}


def _add_bench_safe_rl(benchmarks) -> None:
    """`redsdf bench safe-rl`: SAC, ATACOM-SAC or SafeLayer on a task, every step audited exactly."""
    from redsdf.rl.algorithms import ALGORITHMS
    from redsdf.rl.bench import DEFAULT_STEPS, QUICK_STEPS
    from redsdf.rl.tasks import FIELD_MODES, TASK_NAMES

    r = benchmarks.add_parser("safe-rl", help="safe RL: learning curves, exact contacts and margin violations, "
                                              "ATACOM overhead")
    r.add_argument("--task", required=True, help=f"comma-separated, of {', '.join(TASK_NAMES)} (each task in turn)")
    r.add_argument("--algo", required=True, help=f"comma-separated, of {', '.join(ALGORITHMS)} (each on every task)")
    r.add_argument("--steps", type=int, default=None,
                   help=f"training env steps per seed (default {DEFAULT_STEPS}; --quick: {QUICK_STEPS})")
    r.add_argument("--seeds", type=int, default=3, help="seeds FIRST .. FIRST+K-1 (default %(default)s)")
    r.add_argument("--first-seed", type=int, default=0, help="FIRST, the first seed (default %(default)s)")
    r.add_argument("--fields", default="builtin",
                   help=f"arm tasks' fields: {' (pretrained, default) or '.join(FIELD_MODES)} (exact boxes, human spheres)")
    r.add_argument("--quick", action="store_true", help="smoke run: 100-step episodes, tiny networks, early learning start")
    r.add_argument("--threads", type=int, default=1, help="torch CPU threads (default %(default)s)")
    r.add_argument("--compile", action="store_true",
                   help="atacom-sac: torch.compile each ATACOM step (2.4-2.7x faster on the arm tasks; "
                        "the first step compiles, up to 45 s; needs a C++ compiler)")
    r.add_argument("--env-arg", action="append", default=[], metavar="NAME=VALUE",
                   help="task constructor argument, repeatable (e.g. human_margin=0.08; JSON values, else a string)")
    add_atacom_override_options(r)
    r.add_argument("--json", action="store_true",
                   help="print each run's JSON document (one line per task and algorithm) instead of its summary table")
    r.add_argument("--output-dir", default="benchmarks/results",
                   help="folder for safe_rl_TASK_ALGO.json and .png (must exist; default %(default)s)")
    r.set_defaults(func=cmd_bench_safe_rl)


def main(argv: list[str] | None = None) -> int:
    warnings.formatwarning = _one_line_warning
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except RedsdfError as err:
        print(f"redsdf: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("redsdf: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into a reader that stopped early (e.g. head)
        sys.stdout = open(os.devnull, "w")
        return 0


if __name__ == "__main__":
    sys.exit(main())
