"""The `redsdf` command line: generate | train | eval | bench | show.

Heavy imports happen inside each command, so `redsdf --help` is instant and only `train`
imports Lightning. Problems the user can fix (usage errors included) print one line,
``redsdf: error: ...``, and exit with status 2; SIGINT exits 130 and SIGTERM 143, with one line
saying what survived (for `train`: the checkpoint ``--resume`` continues from). Only rank 0 of a
distributed run prints.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import json
import math
import os
import re
import signal
import sys
import types
import typing
import warnings

from redsdf.errors import Interrupted, RedsdfError

T = typing.TypeVar("T")


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    return f"redsdf: warning: {message}\n"


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line, ``redsdf: error: ...``, exit status 2."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(2, f"redsdf: error: {message} (see `{self.prog} --help`)\n")


def count(text: str) -> int:
    """argparse type: a whole number >= 1 (points, configurations)."""
    value = whole_number(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, got '{text}'")
    return value


def whole_number(text: str) -> int:
    """argparse type: a whole number >= 0 (seeds)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got '{text}'") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 0, got '{text}'")
    return value


def finite(text: str) -> float:
    """argparse type: a finite number (coordinates, m)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got '{text}'")
    return value


def is_rank_zero() -> bool:
    """Whether this process is the first of a distributed run (or the only one): only it prints. Read
    from the environment Lightning's launcher gives each process, so no Lightning import is needed."""
    return all(os.environ.get(name, "0") == "0" for name in ("RANK", "LOCAL_RANK", "NODE_RANK"))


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
        if args.labels != "igl":
            raise RedsdfError(f"--labels {args.labels} labels meshes only: robots are labelled exactly (--labels igl)")
        robot = _robot_from_args(args)
        if args.motion:
            from redsdf.kinematics import human_motion
            configs = human_motion(args.motion, args.configs, seed=args.seed, robot=robot).to(torch.float64)
        else:
            configs = sample_free_configurations(robot, args.configs, seed=args.seed, progress=not args.quiet,
                                                 workers=args.workers)
        sampling = SamplingConfig(**{**ROBOT_SAMPLING.as_dict(), **counts, **ranges})
        data = generate_robot_dataset(robot, configs, sampling, source=args.robot or args.urdf, progress=not args.quiet,
                                      workers=args.workers)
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
                                     source=args.mesh, progress=not args.quiet, labels=args.labels)
        what = args.mesh
    try:
        write_dataset(args.output, data)
    except KeyboardInterrupt as stop:
        raise Interrupted(getattr(stop, "signum", signal.SIGINT), "no dataset written") from None
    print(f"wrote {len(data)} labelled points of {what} to {args.output}")
    return 0


def cmd_train(args) -> int:
    from redsdf.training.config import TrainConfig
    from redsdf.training.fit import train_field

    config = config_from_args(TrainConfig, args)
    meta = train_field(args.data, args.output, config, run_dir=args.run_dir, resume=args.resume,
                       progress=not args.quiet)
    if not is_rank_zero():
        return 0
    best = meta["train"]["best_val_mae_mm"]
    print(f"wrote {args.output}: {meta['train']['steps']} steps, validation MAE "
          f"{'n/a' if best is None else f'{best:.3f} mm'}")
    return 0


def cmd_eval(args) -> int:
    """Shell metrics of a field, or with ``--certify`` its certificate written into the file."""
    from redsdf.fields.io import BUILTIN_PREFIX, load_field

    if args.certify and str(args.field).startswith(BUILTIN_PREFIX) and not args.output:
        raise RedsdfError(f"'{args.field}' is a shipped field: give -o FILE to write the certified copy there")
    if args.output and not args.certify:
        raise RedsdfError("-o writes a certified copy of the field: use it with --certify")
    if args.output:
        from redsdf._atomic import check_output_path
        check_output_path(args.output)
    field = load_field(args.field)
    if args.certify:
        from redsdf.evaluation.certify import CERTIFY_POINTS
    points = args.points or (CERTIFY_POINTS if args.certify else 20_000)
    if args.robot or args.urdf:
        cert, metrics = _eval_robot_field(field, args, points)
    else:
        cert, metrics = _eval_mesh_field(field, args, points)
    if args.certify:
        from redsdf.evaluation.certify import describe
        from redsdf.fields.io import save_field
        output = args.output or args.field
        save_field(field, output, {**field.metadata, "certified": cert})
        print(json.dumps(cert, allow_nan=False) if args.json else "\n".join(describe(cert)))
        if not args.json:
            print(f"wrote the certificate into {output}")
        return 0
    if args.json:
        print(json.dumps(metrics, allow_nan=False))
    else:
        print(f"{'shell':<8}{'n':>8}{'MAE mm':>10}{'p95 mm':>10}{'max mm':>10}{'over 1 cm':>11}")
        for name, m in metrics.items():
            print(f"{name:<8}{m['n']:>8}{m['mae_mm']:>10.3f}{m['p95_mm']:>10.3f}{m['max_mm']:>10.2f}{m['over_1cm_frac']:>11.4f}")
        if args.plot:
            print(f"wrote {args.plot}")
    return 0


def _eval_robot_field(field, args, points: int) -> tuple[dict | None, dict | None]:
    """``(certificate, None)`` with ``--certify``, else ``(None, shell metrics)`` of a robot field on
    held-out configurations (random collision-free ones, plus ``--motion`` frames if given)."""
    from redsdf.data.articulated import sample_free_configurations
    if args.plot:
        raise RedsdfError("--plot is for rigid meshes: drop it when evaluating a robot field")
    robot = _robot_from_args(args)
    if field.q_dim != robot.num_joints:
        raise RedsdfError(f"the field takes {field.q_dim} joints but '{robot.name}' has {robot.num_joints}: "
                          "evaluate it on the robot it was trained on")
    configs = {"random": sample_free_configurations(robot, args.configs, seed=args.seed, progress=not args.quiet)}
    if args.motion:
        import torch

        from redsdf.kinematics import human_motion
        configs[f"motion:{args.motion}"] = human_motion(args.motion, args.configs, seed=args.seed,
                                                        robot=robot).to(torch.float64)
    if args.certify:
        from redsdf.evaluation.certify import certify_robot_field
        return certify_robot_field(field, robot, configs, points, seed=args.seed, progress=not args.quiet,
                                   source=args.robot or args.urdf), None
    import torch

    from redsdf.evaluation.shells import evaluate_articulated
    return None, evaluate_articulated(field, robot, torch.cat(list(configs.values())), n_per_shell=points,
                                      seed=args.seed)


def _eval_mesh_field(field, args, points: int) -> tuple[dict | None, dict | None]:
    """``(certificate, None)`` with ``--certify``, else ``(None, shell metrics)`` of a rigid field
    (and its ``--plot``)."""
    from redsdf.data.meshes import load_mesh
    if not args.mesh:
        raise RedsdfError("evaluate against what? give --mesh MESH, or --robot NAME / --urdf PATH")
    if field.q_dim:
        raise RedsdfError(f"this field is articulated ({field.q_dim} joints): evaluate it with --robot or --urdf")
    if args.motion:
        raise RedsdfError("--motion is for a robot field (--robot human): drop it for a mesh")
    mesh = load_mesh(args.mesh)
    check_same_source(field, mesh, args.mesh)
    if args.certify:
        from redsdf.evaluation.certify import certify_mesh_field
        if args.plot:
            raise RedsdfError("--plot shows an evaluation, not a certificate: run it without --certify")
        return certify_mesh_field(field, mesh, points, seed=args.seed, progress=not args.quiet), None
    from redsdf.evaluation.shells import evaluate_field
    metrics = evaluate_field(field, mesh, n_per_shell=points, seed=args.seed)
    if args.plot:
        from redsdf.evaluation.plot import plot_slice
        plot_slice(field, mesh, args.plot, normal_axis=args.slice_axis, at=args.slice_at)
    return None, metrics


def check_same_source(field, mesh, source: str) -> None:
    """Refuse to evaluate ``field`` against a ``mesh`` other than the one its training data came from
    (the ``source_hash`` in its metadata; fields without one are not checked)."""
    from redsdf.data.meshes import mesh_hash

    recorded = getattr(field, "metadata", {}).get("source_hash")
    if recorded and recorded != mesh_hash(mesh):
        trained_on = field.metadata.get("object", "another mesh")
        raise RedsdfError(f"mesh '{source}' is not the one this field was trained on ('{trained_on}', another "
                          "geometry hash): evaluate it against that mesh")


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
                              first_seed=args.first_seed, atacom_overrides=atacom_overrides(args),
                              envs=args.envs, gradient_steps=args.gradient_steps,
                              learning_rate=args.learning_rate, eval_episodes=args.eval_episodes,
                              calibration_states=args.calibration_states)
            if _reported(doc, summary_table, args.json):
                return 130
    return 0


def _reported(doc: dict, table, as_json: bool) -> bool:
    """Print a training benchmark's document (``as_json``) or its ``table(doc)``; whether it was interrupted
    (then one line on stderr says what was written)."""
    if as_json:
        print(json.dumps(doc), flush=True)
    else:
        print(table(doc), end="", flush=True)
    if doc["interrupted"]:
        print(f"redsdf: interrupted: wrote what was logged to {doc['files']['json']}", file=sys.stderr)
    return doc["interrupted"]


def cmd_bench_sct(args) -> int:
    from redsdf.rl.sct_bench import run_sct, sct_summary_table

    def listed(text: str) -> list[str]:  # run_sct checks the names
        return _names(text, lambda name: None)

    doc = run_sct(args.task, None if args.settings is None else listed(args.settings), listed(args.algo), args.seeds,
                  args.episodes, args.quick, args.threads, args.output_dir, first_seed=args.first_seed,
                  template=args.template)
    return 130 if _reported(doc, sct_summary_table, args.json) else 0


def cmd_show(args) -> int:
    """The metadata of a dataset or field file as JSON on stdout; a field's certificate, if any,
    also as a table on stderr."""
    if args.path.endswith((".h5", ".hdf5")):
        from redsdf.data.dataset import read_dataset
        data = read_dataset(args.path)
        print(json.dumps({"points": len(data), "configs": len(data.configs), "q_dim": data.q_dim, **data.attrs},
                         indent=2))
    else:
        from redsdf.fields.io import read_field_file
        payload = read_field_file(args.path)
        config = dict(payload["config"])
        if "kinematics" in config:  # the hull planes are thousands of numbers: their shape says enough
            config["kinematics"] = {k: (f"{len(v)} links x {len(v[0])} planes" if k.startswith("hull_") else v)
                                    for k, v in config["kinematics"].items()}
        print(json.dumps({"class": payload["class"], "config": config, "metadata": payload["metadata"]}, indent=2))
        if "certified" in payload["metadata"]:
            from redsdf.evaluation.certify import describe
            print("\n".join(describe(payload["metadata"]["certified"])), file=sys.stderr)
    return 0


def option_flag(field: dataclasses.Field) -> str:
    """The command-line flag of a settings dataclass field: its metadata's ``flag``, else
    ``--name-with-dashes`` (``--no-name`` for a boolean that is on by default)."""
    if "flag" in field.metadata:
        return field.metadata["flag"]
    name = field.name.replace("_", "-")
    return f"--no-{name}" if field.default is True else f"--{name}"


def _value_parser(hint: object) -> typing.Callable[[str], object]:
    """argparse's ``type`` for a field annotated ``hint``: int, float, str, ``str | int`` (a
    number if it is one), and for an optional field "none" -> None."""
    union = isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union
    parts = typing.get_args(hint) if union else (hint,)
    kinds = [p for p in parts if p is not type(None)]
    if set(kinds) == {str, int}:
        def base(text: str) -> object:
            return int(text) if text.lstrip("-").isdigit() else text
    else:
        base = kinds[0]
    if len(kinds) == len(parts):
        return base

    def optional(text: str) -> object:
        return None if text.lower() == "none" else base(text)

    optional.__name__ = getattr(base, "__name__", "value")
    return optional


def _settings_groups(cls: type) -> list[tuple[type, list[tuple[dataclasses.Field, object]]]]:
    """The settings of the dataclass ``cls`` as ``(declaring class, [(field, type hint)])``, ``cls``'s
    own first, then those it inherits, then those of its dataclass-valued fields; each group in
    the order its class declares them."""
    hints = typing.get_type_hints(cls)
    declared = {c: list(c.__dict__.get("__annotations__", {})) for c in cls.__mro__ if dataclasses.is_dataclass(c)}
    groups: dict[type, list] = {c: [] for c in declared}
    nested = []
    for field in dataclasses.fields(cls):
        hint = hints[field.name]
        if dataclasses.is_dataclass(hint):
            nested += _settings_groups(hint)
        else:
            groups[next(c for c, names in declared.items() if field.name in names)].append((field, hint))
    for c, members in groups.items():
        members.sort(key=lambda member: declared[c].index(member[0].name))
    return [(c, members) for c, members in groups.items() if members] + nested


def add_config_options(parser: argparse.ArgumentParser, cls: type) -> None:
    """One option per setting of the dataclass ``cls`` (see :func:`option_flag`), its type, default,
    help and choices taken from the field, grouped by the dataclass that declares it; the
    option's dest is the field's name."""
    for owner, members in _settings_groups(cls):
        summary = inspect.cleandoc(owner.__doc__ or "").split("\n\n")[0].replace("\n", " ")
        group = parser.add_argument_group(f"{owner.__name__} settings", summary)
        for field, hint in members:
            default = field.default if field.default is not dataclasses.MISSING else field.default_factory()
            help_text = field.metadata.get("help", "")
            if hint is bool:
                group.add_argument(option_flag(field), dest=field.name,
                                   action="store_false" if default else "store_true",
                                   help=f"{help_text} ({'on' if default else 'off'} by default: this flag turns it "
                                        f"{'off' if default else 'on'})")
                continue
            shown = "none" if default is None else default
            group.add_argument(option_flag(field), dest=field.name, type=_value_parser(hint), default=default,
                               choices=field.metadata.get("choices"), help=f"{help_text} (default {shown})")


def config_from_args(cls: type[T], args: argparse.Namespace) -> T:
    """The dataclass ``cls`` (nested dataclasses included) from options added by :func:`add_config_options`."""
    hints = typing.get_type_hints(cls)
    values = {}
    for field in dataclasses.fields(cls):
        hint = hints[field.name]
        nested = dataclasses.is_dataclass(hint)
        values[field.name] = config_from_args(hint, args) if nested else getattr(args, field.name)
    return cls(**values)


def _chosen_parser(parser: argparse.ArgumentParser, args: argparse.Namespace) -> argparse.ArgumentParser:
    """The (sub-)parser that read ``args``: the deepest subcommand chosen."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction) and getattr(args, action.dest, None) in action.choices:
            return _chosen_parser(action.choices[getattr(args, action.dest)], args)
    return parser


def in_cli_terms(err: RedsdfError, parser: argparse.ArgumentParser, args: argparse.Namespace) -> str:
    """``err``'s message with the parameters it names (``err.params``) spelt as the command's flags:
    ``max_minutes`` -> ``--max-minutes``, ``far_field='links'`` -> ``--far-field links``,
    ``kinematics=False`` -> ``--no-kinematics``, ``resume=True`` -> ``--resume``."""
    message = str(err)
    actions = {a.dest: a for a in _chosen_parser(parser, args)._actions if a.option_strings}
    for name in err.params:
        action = actions.get(name)
        if action is None:
            continue
        flag = max(action.option_strings, key=len)
        if action.nargs == 0:  # a switch: only name=<what the switch sets> is the switch
            message = re.sub(rf"(?<![\w-]){name}={action.const}(?!\w)", flag, message)
            continue
        message = re.sub(rf"(?<![\w-]){name}=(['\"]?)([^'\"\s,;:)]+)\1", lambda m: f"{flag} {m.group(2)}", message)
        message = re.sub(rf"(?<![\w-]){name}(?![\w=])", flag, message)
    return message


def build_parser() -> argparse.ArgumentParser:
    from redsdf.data.label_backends import LABEL_BACKENDS
    from redsdf.data.sampling import ROBOT_SAMPLING as R
    from redsdf.data.sampling import SamplingConfig as S
    from redsdf.training.config import TrainConfig

    parser = OneLineParser(prog="redsdf",
                                     description="Regularized deep signed distance fields for safe robot learning.")
    sub = parser.add_subparsers(dest="command", required=True)

    g = sub.add_parser("generate", help="sample and exactly label points around a mesh, write HDF5")
    g.add_argument("mesh", nargs="?", help="mesh file (anything trimesh reads) or builtin:table / builtin:shelf")
    g.add_argument("--robot", help="a named robot model instead of a mesh: panda, panda_arm, tiago, iiwa, human")
    g.add_argument("--urdf", help="any robot URDF instead of a mesh")
    g.add_argument("--configs", type=count, default=1000, help="configurations of the robot (default 1000)")
    g.add_argument("--motion",
                   help="take the configurations from a generated human motion (walk, reach, handover, bend, random)")
    g.add_argument("-o", "--output", required=True, help="dataset file to write (.h5)")
    g.add_argument("--surface", type=whole_number, default=None,
                   help=f"points on the surface (default {S.surface}; per configuration for robots: {R.surface})")
    g.add_argument("--near", type=whole_number, default=None,
                   help=f"points offset along the normal by N(0, near-sigma) (default {S.near}; robots {R.near})")
    g.add_argument("--mid", type=whole_number, default=None,
                   help=f"points near-sigma .. mid-max off the surface, and in the grown box (default {S.mid}; "
                        f"robots {R.mid})")
    g.add_argument("--far", type=whole_number, default=None,
                   help=f"points in the far shell (default {S.far}; robots {R.far})")
    g.add_argument("--near-sigma", type=float, default=S.near_sigma,
                   help=f"std of near offsets, m (default {S.near_sigma})")
    g.add_argument("--mid-max", type=float, default=S.mid_max, help=f"largest mid offset, m (default {S.mid_max})")
    g.add_argument("--far-radius", type=float, default=S.far_radius,
                   help=f"the far shell reaches this far beyond the bounding sphere, m (default {S.far_radius})")
    g.add_argument("--seed", type=whole_number, default=S.seed)
    g.add_argument("--workers", type=count, default=1,
                   help="robots: processes that check and label configurations (default 1; the dataset does not "
                        "depend on it; more than one per free core does not help)")
    g.add_argument("--labels", choices=LABEL_BACKENDS, default="igl",
                   help="label backend for a mesh: igl, exact (default), or mesh-to-sdf, approximate, needs "
                        "pip install 'redsdf[mesh-to-sdf]' (docs/labels.md compares them); robots: igl only")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    g.set_defaults(func=cmd_generate)

    t = sub.add_parser("train", help="train a field (ReDSDF or a baseline) on a dataset (Lightning)")
    t.add_argument("data", help="dataset written by `redsdf generate`")
    t.add_argument("-o", "--output", required=True, help="field file to write (.pt)")
    t.add_argument("--resume", action="store_true", help="continue from the run folder's last checkpoint")
    t.add_argument("--run-dir", default=None, help="checkpoints and logs (default: OUTPUT_STEM_run next to the output)")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    add_config_options(t, TrainConfig)
    t.set_defaults(func=cmd_train)

    e = sub.add_parser("eval", help="accuracy of a field against exact distances in four shells; --certify stores "
                       "its measured overestimate in the file")
    e.add_argument("field", help="field file written by `redsdf train`")
    e.add_argument("--certify", action="store_true",
                   help="measure the largest and the 99.99th-percentile overestimate per shell on 10^6 points per "
                   "shell (unless --points) and store them in the field file")
    e.add_argument("-o", "--output", default=None, help="with --certify: write the certified field here instead")
    e.add_argument("--motion", default=None, help="robot fields: also held-out frames of this generated motion "
                   "(the human's reach, walk, handover, bend), as many as --configs")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.add_argument("--mesh", help="the object's mesh file or builtin:NAME")
    e.add_argument("--robot", help="evaluate a robot field on held-out random configurations of this named model")
    e.add_argument("--urdf", help="... or of this URDF")
    e.add_argument("--configs", type=count, default=200, help="held-out configurations (default 200)")
    e.add_argument("--json", action="store_true", help="print one JSON object {near, mid, far, beyond}")
    e.add_argument("--plot", default=None, help="write a slice plot (PNG) here")
    e.add_argument("--slice-axis", choices=["x", "y", "z"], default="y", help="normal of the slice plane (default y)")
    e.add_argument("--slice-at", type=finite, default=None,
                   help="coordinate of the slice plane, m (default: the centre)")
    e.add_argument("--points", type=count, default=None,
                   help="test points per shell (default 20000; 10^6 with --certify)")
    e.add_argument("--seed", type=whole_number, default=12345)
    e.set_defaults(func=cmd_eval)

    b = sub.add_parser("bench", help="benchmarks: each prints its results and writes them to --output-dir")
    benchmarks = b.add_subparsers(dest="benchmark", required=True, metavar="BENCHMARK")
    _add_bench_extrapolation(benchmarks)  # one _add_bench_NAME(benchmarks) per benchmark
    _add_bench_safe_rl(benchmarks)
    _add_bench_sct(benchmarks)
    _add_bench_vector(benchmarks)
    _add_bench_safety_cost(benchmarks)

    s = sub.add_parser("show", help="print the metadata of a dataset (.h5) or field file")
    s.add_argument("path")
    s.set_defaults(func=cmd_show)
    return parser


def _add_bench_extrapolation(benchmarks) -> None:
    """`redsdf bench extrapolation`: ReDSDF against the baselines, same data, same budget."""
    from redsdf.evaluation.extrapolation import OBJECTS, BenchSettings

    x = benchmarks.add_parser("extrapolation",
                              help="ReDSDF vs DeepSDF and ECoMaNN: accuracy per shell, far from the data")
    x.add_argument("--objects", default=",".join(OBJECTS),
                   help=f"comma-separated builtin meshes and robots (default {','.join(OBJECTS)})")
    x.add_argument("--minutes", type=float, default=None,
                   help=f"training budget per model and object (default {BenchSettings.minutes:g}: 18 min of "
                        "training for all four objects; --quick: 1/6)")
    x.add_argument("--quick", action="store_true",
                   help="smoke run: tiny datasets, 10 s per model, 2000 test points per shell")
    x.add_argument("--threads", type=int, default=BenchSettings.threads, help="torch CPU threads (default %(default)s)")
    x.add_argument("--json", action="store_true", help="print the JSON document instead of the Markdown table")
    x.add_argument("--output-dir", default="benchmarks/results",
                   help="folder for extrapolation.json, .md and .png (created if missing; default %(default)s)")
    x.set_defaults(func=cmd_bench_extrapolation)


def cmd_bench_safety_cost(args) -> int:
    from redsdf.rl.safety_cost import run_safety_cost, summary_table
    from redsdf.rl.tasks import check_task

    tasks = _names(args.tasks, check_task)
    os.makedirs(args.output_dir, exist_ok=True)
    doc = run_safety_cost(tasks, args.steps, args.hold, args.seed, args.sac_steps, args.threads,
                          os.path.join(args.output_dir, "safety_cost.json"))
    print(json.dumps(doc) if args.json else summary_table(doc), end="\n" if args.json else "")
    return 0


def _add_random_action_options(parser: argparse.ArgumentParser) -> None:
    """``--hold``, ``--seed`` and ``--threads`` of the benchmarks that time tasks under random actions."""
    parser.add_argument("--hold", type=int, default=10, help="steps each random action is held (default %(default)s)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (default %(default)s)")


def _add_bench_safety_cost(benchmarks) -> None:
    """`redsdf bench safety-cost`: ATACOM and HRI's shield against a SAC training step, every task in one run."""
    from redsdf.envs import TASKS

    c = benchmarks.add_parser("safety-cost", help="ATACOM and the HRI shield as a share of a SAC training step "
                                                  "(env step + ATACOM + shield + one gradient step)")
    c.add_argument("--tasks", default=",".join(TASKS), help=f"comma-separated (default {','.join(TASKS)})")
    c.add_argument("--steps", type=int, default=300, help="timed steps per task (default %(default)s)")
    c.add_argument("--sac-steps", type=int, default=50, help="timed SAC gradient steps per task (default %(default)s)")
    _add_random_action_options(c)
    c.add_argument("--json", action="store_true", help="print the JSON document instead of the Markdown table")
    c.add_argument("--output-dir", default="benchmarks/results",
                   help="folder for safety_cost.json and .png (created if missing; default %(default)s)")
    c.set_defaults(func=cmd_bench_safety_cost)


def add_atacom_override_options(parser: argparse.ArgumentParser) -> None:
    """``--action-scale``, ``--human-slack-beta``, ``--shield``, ``--shield-choice``, ``--shield-reuse`` and
    ``--shield-observation``: replacements of ``atacom_settings`` for the ATACOM-based algorithms
    (atacom-sac, d-atacom)."""
    parser.add_argument("--action-scale", type=float, default=None,
                        help="atacom-sac: tangent speed of a unit action, rad/s or m/s (default: the task's)")
    parser.add_argument("--human-slack-beta", type=float, default=None,
                        help="atacom-sac on hri: β (1/m) of the human rows' slack "
                             "(default: HUMAN_SLACK_BETA, atacom_settings('hri')'s)")
    parser.add_argument("--shield", action=argparse.BooleanOptionalAction, default=None,
                        help="atacom-sac on hri: the backup shield that checks each control against the human's "
                             "predicted motion (constant velocity, 0.6 s) and steps aside in time; on by default "
                             "on hri, --no-shield turns it off")
    parser.add_argument("--shield-choice", default=None,
                        help="atacom-sac on hri with the shield: which safe backup is sent, nearest (to ATACOM's "
                             "control) or safest (default: BackupShield's)")
    parser.add_argument("--shield-reuse", action=argparse.BooleanOptionalAction, default=None,
                        help="atacom-sac on hri with the shield: send the previous backup again while it keeps its "
                             "room (default on); --no-shield-reuse plans anew at every backup step")
    parser.add_argument("--shield-observation", action="store_true", default=None,
                        help="atacom-sac on hri with the shield: append the shield's last intervention "
                             "(1: the backup replaced the action) to the agent's observation")


def atacom_overrides(args: argparse.Namespace) -> dict[str, float | bool]:
    """The ATACOM settings given by :func:`add_atacom_override_options`' options."""
    from redsdf.envs import ATACOM_OVERRIDES

    return {name: getattr(args, name) for name in ATACOM_OVERRIDES if getattr(args, name) is not None}


def _add_bench_safe_rl(benchmarks) -> None:
    """`redsdf bench safe-rl`: SAC, ATACOM-SAC, SafeLayer or D-ATACOM on tasks, every step audited exactly."""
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
                   help=f"arm tasks' fields: {' (pretrained, default) or '.join(FIELD_MODES)} "
                        "(exact boxes, human spheres)")
    r.add_argument("--quick", action="store_true",
                   help="smoke run: 100-step episodes, tiny networks, early learning start")
    r.add_argument("--threads", type=int, default=1, help="torch CPU threads (default %(default)s)")
    r.add_argument("--envs", type=int, default=1,
                   help="N environments at once (SAC's n_envs; N > 1: sac and atacom-sac on navigation, table, "
                        "shelf, hri with --no-shield; default %(default)s)")
    r.add_argument("--gradient-steps", type=int, default=None, metavar="G",
                   help="SAC gradient steps per (batched) step (default 1)")
    r.add_argument("--learning-rate", type=float, default=None, metavar="LR",
                   help="SAC's learning rate (default 3e-4)")
    r.add_argument("--eval-episodes", type=int, default=None, metavar="N",
                   help="deterministic episodes of the final policy after training (one environment; 0: none; "
                        "default 50, --quick 2)")
    r.add_argument("--calibration-states", type=int, default=None, metavar="N",
                   help="spf, dspf: states at which the critic's safe probability is checked against rollouts "
                        "(0: none; default 50, --quick 4)")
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


def _add_bench_sct(benchmarks) -> None:
    """`redsdf bench sct`: RL against RL with a shared control template, sparse against shaped rewards."""
    from redsdf.rl.sct_bench import ALGOS, DEFAULT_EPISODES, DEFAULT_SETTINGS, SCT_TASK_NAMES, SETTINGS

    r = benchmarks.add_parser("sct", help="shared control templates: RL-SCT against RL on pouring and insertion")
    r.add_argument("--task", required=True, choices=SCT_TASK_NAMES)
    r.add_argument("--settings", default=None,
                   help=f"comma-separated, of {', '.join(SETTINGS)} (default: pour "
                        f"{','.join(DEFAULT_SETTINGS['pour'])}; insert {','.join(DEFAULT_SETTINGS['insert'])})")
    r.add_argument("--algo", default="sac", help=f"comma-separated, of {', '.join(ALGOS)} (default %(default)s)")
    r.add_argument("--seeds", type=int, default=5, help="seeds FIRST .. FIRST+K-1 per setting (default %(default)s)")
    r.add_argument("--first-seed", type=int, default=0, help="FIRST, the first seed (default %(default)s)")
    r.add_argument("--episodes", type=int, default=None,
                   help="training episodes per run (default: pour "
                        f"{DEFAULT_EPISODES['pour']}, insert {DEFAULT_EPISODES['insert']})")
    r.add_argument("--template", default=None, metavar="FILE.toml",
                   help="a template file (docs/sct.md) for the rl-sct-* settings instead of the task's built-in one")
    r.add_argument("--quick", action="store_true", help="smoke run: 3 short episodes, tiny networks")
    r.add_argument("--threads", type=int, default=1, help="torch CPU threads (default %(default)s)")
    r.add_argument("--json", action="store_true", help="print the JSON document instead of the summary table")
    r.add_argument("--output-dir", default="benchmarks/results",
                   help="folder for sct_TASK.json and its PNGs (must exist; default %(default)s)")
    r.set_defaults(func=cmd_bench_sct)
def _add_bench_vector(benchmarks) -> None:
    """`redsdf bench vector`: steps per second of a batched task with and without ATACOM, per number of environments."""
    from redsdf.evaluation.vector import VECTOR_TASK_NAMES

    v = benchmarks.add_parser("vector", help="batched tasks: environment steps per second with and without ATACOM, "
                                             "and the ATACOM share, for each number of environments")
    v.add_argument("--task", required=True, help=f"one of {', '.join(VECTOR_TASK_NAMES)}")
    v.add_argument("--envs", default="1,8,64,256", help="comma-separated numbers of environments (default %(default)s)")
    v.add_argument("--steps", type=int, default=200,
                   help="timed steps per number of environments (default %(default)s)")
    _add_random_action_options(v)
    v.add_argument("--no-profile", action="store_true", help="skip the cProfile of the largest N up to 64")
    v.add_argument("--exact-field", action="store_true",
                   help="arm tasks: the vector tasks' learned field exact everywhere, not screened by its box prior "
                        "beyond VECTOR_FIELD_SCREEN")
    v.add_argument("--output-dir", default="benchmarks/results",
                   help="folder for vector_TASK.json and .png (created if missing; default %(default)s)")
    v.set_defaults(func=cmd_bench_vector)


def cmd_bench_vector(args) -> int:
    from redsdf.evaluation.vector import parse_envs, run_vector_bench

    doc = run_vector_bench(args.task, parse_envs(args.envs), args.steps, args.threads, args.output_dir, hold=args.hold,
                           seed=args.seed, profile=not args.no_profile, exact_field=args.exact_field)
    print(json.dumps({key: doc[key] for key in ("task", "single", "envs")}, indent=2))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run the command ``argv`` (default: ``sys.argv[1:]``) and return its exit status: 0, 2 for a
    problem the user can fix (one line on stderr), 128 + the signal's number when SIGINT (130) or
    SIGTERM (143) stops it (one line saying what survived). Only rank 0 of a distributed run prints."""
    from redsdf._signals import signals_raise

    parser = args = None
    try:
        # a SIGTERM unwinds like Ctrl-C (atomic writes clean up); either stops the command even where a
        # library swallowed the exception it raised
        with signals_raise((signal.SIGTERM,)) as terminated, \
                signals_raise((signal.SIGINT,), lambda signum: KeyboardInterrupt()) as interrupted:
            warnings.formatwarning = _one_line_warning
            parser = build_parser()
            args = parser.parse_args(argv)
            status = args.func(args)
            if terminated:
                raise Interrupted(terminated[0])
            if interrupted:
                raise KeyboardInterrupt
            return status
    except RedsdfError as err:
        return _fail(2, in_cli_terms(err, parser, args) if args is not None else str(err))
    except KeyboardInterrupt as stop:
        detail = in_cli_terms(stop, parser, args) if isinstance(stop, Interrupted) and args is not None else ""
        status = getattr(stop, "status", 128 + signal.SIGINT)
        return _fail(status, f"interrupted ({signal.Signals(status - 128).name})" + (f": {detail}" if detail else ""))
    except BrokenPipeError:  # output piped into a reader that stopped early (e.g. head)
        sys.stdout = open(os.devnull, "w")
        return 0


def _fail(status: int, message: str) -> int:
    if is_rank_zero():
        print(f"redsdf: error: {message}", file=sys.stderr)
    return status

if __name__ == "__main__":
    sys.exit(main())
