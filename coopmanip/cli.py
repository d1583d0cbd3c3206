"""The ``coopmanip`` command line.

Each sub-command lives in a small function; heavy modules are imported only by the command that
needs them. A user's mistake exits with code 2 and a one-line message, never a traceback. A
replay whose metrics miss its script's checks exits with code 1 (its outputs are written).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from coopmanip.errors import CoopManipError

#: the help of every --scene option (argparse adds the default where there is one)
SCENE_HELP = "a preset (e.g. paper-real) or a scene file (.yaml)"


def _scene_and_out(args: argparse.Namespace, suffix: str) -> tuple[str, Path]:
    """``[SCENE] OUT`` or ``OUT --scene SCENE``: the scene and the output file, checked."""
    paths = list(args.paths)
    if len(paths) > 2 or (len(paths) == 2 and args.scene is not None):
        raise CoopManipError(f"give the scene once, as --scene SCENE or before OUT, and one "
                             f"OUT{suffix} file; got {' '.join(paths)}")
    scene = paths[0] if len(paths) == 2 else args.scene
    if scene is None:
        raise CoopManipError(f"which scene? give --scene SCENE (a preset, e.g. paper-real) "
                             f"and OUT{suffix}")
    out = Path(paths[-1])
    if out.suffix.lower() != suffix:
        raise CoopManipError(f"OUT must be a {suffix} file, got {str(out)!r}")
    return scene, out


def _render_scene(args: argparse.Namespace) -> int:
    from coopmanip._gl import set_default_gl

    scene, out = _scene_and_out(args, ".png")
    set_default_gl()
    from coopmanip.render import render_still

    render_still(scene, out, width=args.width, height=args.height,
                 camera=args.camera, settle_s=args.settle)
    print(f"wrote {out}")
    return 0


def _render_modes(args: argparse.Namespace) -> int:
    from coopmanip._gl import set_default_gl

    set_default_gl()
    from coopmanip.render import render_modes

    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise CoopManipError(f"OUT must be a .png file, got {str(out)!r}")
    for p in render_modes(args.scene, out, width=args.width, height=args.height,
                          seconds=args.seconds, camera=args.camera):
        moved = max(p["ee_moved_m"] + p["base_moved_m"])
        print(f"group {p['group']} ({p['mode']}): moved up to {100 * moved:.1f} cm"
              + (f"; ended: {p['termination']}" if p["termination"] else ""))
    print(f"wrote {out}")
    return 0


def _export_xml(args: argparse.Namespace) -> int:
    import mujoco

    from coopmanip.models.scene import build_spec

    scene, out = _scene_and_out(args, ".xml")
    spec = build_spec(scene)
    spec.compile()
    xml = spec.to_xml()
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(xml)
    model = mujoco.MjModel.from_xml_path(str(out))  # it loads as written
    print(f"wrote {out} ({model.nbody} bodies, {model.ngeom} geoms, {model.nu} actuators); "
          f"open it with: python -m mujoco.viewer --mjcf {out}")
    return 0


def modes_table(scene: str) -> str:
    """The mode table of a scene (the paper's Table 1 for ``paper-real``), as Markdown."""
    from coopmanip.controllers.modes import GROUP_NAMES, enumerate_modes, mode_groups
    from coopmanip.models.config import scene_preset
    from coopmanip.policies.devices import axes_read, target_text

    cfg = scene_preset(scene)
    modes = enumerate_modes(cfg)
    n, m = cfg.n_manipulators, cfg.n_mobile_bases
    lines = [
        f"scene {cfg.name}: n = {n} manipulators, m = {m} mobile bases -> {len(modes)} modes "
        f"in {len(mode_groups(modes))} groups (Equation 1)",
        "",
        "| id | group | target | label | drives | object | axes read |",
        "|---|---|---|---|---|---|---|",
    ]
    for md in modes:
        k = [x.id for x in modes if x.group == md.group].index(md.id)
        lines.append(f"| {md.id} | {md.group} {GROUP_NAMES[md.group]} | {k} | `{md.label}` | "
                     f"{target_text(md)} | {md.object} | {', '.join(axes_read(md))} |")
    lines += ["", "A script names a mode by its label or by [group, target]."]
    return "\n".join(lines)


def _modes(args: argparse.Namespace) -> int:
    print(modes_table(args.scene))
    return 0


def _replay(args: argparse.Namespace) -> int:
    from coopmanip.experiments.replay import replay

    res = replay(args.script, args.out, scene=args.scene, base_fidelity=args.fidelity,
                 seed=args.seed, video=args.video, plots=not args.no_plots,
                 progress=None if not args.quiet else False, grasp=args.grasp)
    if args.scene and res.script.scene and res.script.scene != args.scene:
        print(f"scene {args.scene} from --scene (the script names {res.script.scene}; "
              "--scene wins)")
    print(res.summary())
    for f in res.files:
        print(f"wrote {f}")
    if not res.passed:
        term = res.trajectory.termination
        why = f"ended early: {term}" if term else "see the FAIL lines"
        print(f"coopmanip replay: {res.script.name} missed its checks ({why})", file=sys.stderr)
        return 1
    return 0


def _teleop(args: argparse.Namespace) -> int:
    from coopmanip.errors import ConfigError
    from coopmanip.experiments.teleop import Session, run_teleop
    from coopmanip.policies import devices

    session = Session(scene=args.scene, base_fidelity=args.fidelity,
                      localisation=args.localisation, seed=args.seed, task=args.task,
                      grasp=args.grasp)
    # check the scene and the mapping before any window opens
    from coopmanip.models.config import scene_preset

    scene_preset(args.scene)
    duration = args.duration
    headless = args.headless

    def robots_of(env):  # noqa: ANN001, ANN202
        return tuple(r.name for r in env.layout.robots)

    if args.device == "keyboard":
        if headless:
            raise ConfigError("--device keyboard reads keys from the MuJoCo viewer; it cannot "
                              "run --headless (use --device gamepad or virtual)")
        kmap = devices.load_keyboard_mapping(args.mapping)

        def make(env):  # noqa: ANN001, ANN202
            return devices.KeyboardOperator(env.modes, robots_of(env), kmap)
    else:
        gmap = devices.load_gamepad_mapping(args.mapping if args.device == "gamepad" else None)
        if args.device == "gamepad":
            pad = devices.SDLGamepad()
            print(f"gamepad: {pad.name}")
            backend: devices.GamepadBackend = pad
        else:
            if args.input is None:
                raise ConfigError("--device virtual needs --input EVENTS.yaml (a virtual "
                                  "gamepad's timeline)")
            backend, end = devices.load_virtual_input(args.input, 1.0 / session.control_hz)
            duration = end if duration is None else min(duration, end)
            headless = True

        def make(env):  # noqa: ANN001, ANN202
            return devices.GamepadOperator(env.modes, robots_of(env), backend, gmap)

    if args.operator is not None:
        # a policy drives; the device is the person who can take over at any moment
        from coopmanip.learning.rl import make_operator
        from coopmanip.policies.shared import SharedControl

        person = make

        def make(env):  # noqa: ANN001, ANN202, F811
            return SharedControl(make_operator(args.operator, env, seed=args.seed),
                                 person(env), release_steps=args.release_steps)

    from coopmanip._gl import window_problem

    why = "" if headless else window_problem()
    if why:
        raise ConfigError(f"the viewer needs a window, but {why}; run --headless (gamepad or "
                          "virtual device)")
    res = run_teleop(session, make, record=args.record, duration=duration,
                     viewer=None if headless else "passive",
                     realtime=not (args.device == "virtual" or args.fast),
                     status=lambda line: print(line), dataset=args.dataset,
                     dataset_format=args.format,
                     dataset_label=args.device if args.operator is None else "shared")
    print(f"{res.steps} control steps in {res.episodes} episode(s); {res.reason}")
    for f in res.files:
        print(f"wrote {f}")
    if res.dataset is not None:
        print(f"recorded {res.dataset.episodes} episode(s), {res.dataset.steps} steps")
        print(f"{res.dataset.dataset_id} {res.dataset.path}")
    return 0


def _build_parser() -> argparse.ArgumentParser:
    from coopmanip import __version__

    parser = argparse.ArgumentParser(
        prog="coopmanip",
        description="Cooperative mobile manipulation teams in MuJoCo (see README.md).",
    )
    parser.add_argument("--version", action="version", version=f"coopmanip {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("render-scene", help="render a still of a scene (a preset or a scene "
                                            "file) to a PNG")
    p.add_argument("paths", nargs="+", metavar="[SCENE] OUT",
                   help="output .png file, after the scene's name if --scene is not given")
    p.add_argument("--scene", default=None, help=SCENE_HELP)
    p.add_argument("--width", type=int, default=960)
    p.add_argument("--height", type=int, default=720)
    p.add_argument("--camera", default="team", help="camera name (default: team)")
    p.add_argument("--settle", type=float, default=0.0,
                   help="simulate this long [s] under a joint hold before rendering")
    p.set_defaults(func=_render_scene)

    p = sub.add_parser("export-xml", help="write a scene as one MJCF file (python -m "
                                          "mujoco.viewer --mjcf OUT.xml opens it)")
    p.add_argument("paths", nargs="+", metavar="[SCENE] OUT",
                   help="output .xml file, after the scene's name if --scene is not given")
    p.add_argument("--scene", default=None, help=SCENE_HELP)
    p.set_defaults(func=_export_xml)

    p = sub.add_parser("render-modes", help="draw one panel per mode group (the paper's "
                                            "Figure 3): the start translucent, the pose after "
                                            "a short command solid")
    p.add_argument("out", help="output .png file")
    p.add_argument("--scene", default="paper-real", help=SCENE_HELP)
    p.add_argument("--width", type=int, default=480, help="panel width [px] (default 480)")
    p.add_argument("--height", type=int, default=360, help="panel height [px] (default 360)")
    p.add_argument("--seconds", type=float, default=1.5,
                   help="how long each panel's command is held [s] (default 1.5)")
    p.add_argument("--camera", default="team", help="camera name (default: team)")
    p.set_defaults(func=_render_modes)

    p = sub.add_parser("modes", help="print the mode table (the paper's Table 1) of a scene")
    p.add_argument("--scene", default="paper-real", help=SCENE_HELP)
    p.set_defaults(func=_modes)

    p = sub.add_parser("replay", help="replay a script headless: trajectory, metrics, plots")
    p.add_argument("script", help="a script file, or a shipped script's name (fig7_roll, "
                                  "fig8_yaw, fig9_sequence, fig13_following)")
    p.add_argument("--out", default=None, help="output folder (default: write nothing)")
    p.add_argument("--scene", default=None,
                   help="run in this preset: it wins over the script's 'scene' field, and "
                        "supplies the scene of a script that has none")
    p.add_argument("--base-fidelity", "--fidelity", dest="fidelity", default=None,
                   choices=("gait", "ideal"), help="legged base fidelity instead of the "
                                                  "script's (--fidelity: the same)")
    p.add_argument("--seed", type=int, default=None, help="reset seed instead of the script's")
    p.add_argument("--grasp", default=None, choices=("weld", "contact"),
                   help="how the hands hold the object: weld (default) or contact (finger "
                        "pad friction alone)")
    p.add_argument("--video", action="store_true", help="also write an mp4 (needs EGL)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_replay)

    p = sub.add_parser("teleop", help="drive a team with a gamepad or the keyboard")
    p.add_argument("--device", default="gamepad", choices=("gamepad", "keyboard", "virtual"),
                   help="gamepad (SDL2, extra 'teleop'), keyboard (MuJoCo viewer keys) or "
                        "virtual (a scripted gamepad: --input FILE, headless)")
    p.add_argument("--scene", default="paper-real", help=SCENE_HELP)
    p.add_argument("--base-fidelity", "--fidelity", dest="fidelity", default=None,
                   choices=("gait", "ideal"),
                   help="legged base fidelity (default: the scene's; --fidelity: the same)")
    p.add_argument("--localisation", default="optitrack",
                   choices=("optitrack", "ground-truth", "optitrack-markers"),
                   help="optitrack (default: the box tracker), ground-truth, or "
                        "optitrack-markers (cameras and markers)")
    p.add_argument("--seed", type=int, default=0, help="reset seed (default 0)")
    p.add_argument("--grasp", default=None, choices=("weld", "contact"),
                   help="how the hands hold the object: weld (default) or contact (finger "
                        "pad friction alone)")
    p.add_argument("--mapping", default=None, help="your gamepad/keyboard mapping YAML "
                                                   "(default: the shipped one)")
    p.add_argument("--record", default=None, metavar="FILE",
                   help="write the session as a replayable script FILE.yaml and its "
                        "trajectory FILE_trajectory.csv")
    p.add_argument("--duration", type=float, default=None, help="stop after this long [s]")
    p.add_argument("--headless", action="store_true", help="no viewer (gamepad, virtual)")
    p.add_argument("--fast", action="store_true", help="do not pace to real time")
    p.add_argument("--input", default=None, help="the virtual gamepad's event file")
    p.add_argument("--task", default="teleop",
                   help="the task the session runs (default teleop; e.g. transport, carry)")
    p.add_argument("--operator", default=None, metavar="OP",
                   help="a policy that drives while the device's person can take over: "
                        "scripted, linear, random, a model zip or a BC model folder")
    p.add_argument("--dataset", default=None, metavar="DIR",
                   help="also write the session's episodes as a dataset in DIR, as coopmanip "
                        "record does (extra datasets)")
    p.add_argument("--format", default="minari", choices=("minari", "lerobot"),
                   help="with --dataset: minari (default) or lerobot")
    p.add_argument("--release-steps", type=int, default=10,
                   help="with --operator: control steps without input before the policy "
                        "drives again (default 10)")
    p.set_defaults(func=_teleop)

    # train / eval (stable-baselines3, extra 'rl'), record (extra 'datasets'), bench and
    # publish: their modules register themselves
    from coopmanip import bench, publish
    from coopmanip.learning import datasets, plot_training, rl

    rl.add_cli(sub)
    plot_training.add_cli(sub)
    datasets.add_cli(sub)
    bench.add_cli(sub)
    publish.add_cli(sub)
    # every sub-command's --help ends each option with its default, where its text does not
    # already say it and there is one to say (not None, not a switch's False)
    for sp in sub.choices.values():
        for action in sp._actions:
            d = action.default
            text = action.help or ""
            if (not action.option_strings or d is None or d is False or d is argparse.SUPPRESS
                    or isinstance(action, argparse._HelpAction) or "default" in text.lower()):
                continue
            action.help = f"{text} (default: %(default)s)" if text else "default: %(default)s"
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args_in = list(sys.argv[1:] if argv is None else argv)
    if "rllib" in args_in and "train" in args_in:
        # before the parser's imports bring in MuJoCo (coopmanip.learning.rllib)
        from coopmanip._gl import check_llvm_order

        check_llvm_order()
    parser = _build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        return func(args)
    except CoopManipError as exc:
        msg = " ".join(str(exc).split())  # one line, whatever the message held
        print(f"coopmanip {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
