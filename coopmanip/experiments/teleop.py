"""The teleoperation loop: a human operator drives the env, in the MuJoCo viewer or headless,
and a recorder writes the session as a replayable script plus its state trajectory.

Recording: :class:`Recorder` logs every action sent at the control rate and writes a script
with one step per change of command (mode by label, the non-zero axes exactly as sent, the
grip of every arm) and the env settings it ran with; next to it, ``NAME_trajectory.csv``, the
state trajectory (:mod:`~coopmanip.experiments.trajectory`). ``coopmanip replay FILE`` with the
same seed reproduces that trajectory exactly (the env is deterministic for a seed and an
action sequence). A reset during the session ends an episode: the first episode is written
to ``FILE``, later ones to ``FILE-2.yaml``, ``FILE-3.yaml`` ...

Mouse perturbations in the viewer (double-click, ctrl-drag) push the physics and are not
recorded: a session that used them does not replay exactly.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from coopmanip.controllers.coupling import AXES
from coopmanip.envs.session import Session
from coopmanip.errors import ConfigError
from coopmanip.experiments.trajectory import Trajectory, TrajectoryLogger
from coopmanip.policies.devices import hud_text
from coopmanip.policies.operator import Command
from coopmanip.policies.script import dump_script


@dataclass
class Recorder:
    """Logs one episode's actions and writes them as a script.

    Attributes:
        session: the env settings.
        modes: the scene's modes; robots: robot names in grip order.
        initial_mode: the mode id the episode was reset into.
    """

    session: Session
    modes: Sequence[Any]
    robots: Sequence[str]
    initial_mode: int = 0
    actions: list[tuple[int, tuple[float, ...], tuple[int, ...]]] = field(default_factory=list)

    def add(self, action: dict[str, Any]) -> None:
        axes = tuple(float(v) for v in np.asarray(action["axes"], dtype=np.float32))
        self.actions.append((int(action["mode"]), axes, tuple(int(g) for g in action["grip"])))

    def document(self, name: str) -> dict[str, Any]:
        """The script document (a dict for :func:`~coopmanip.policies.script.dump_script`)."""
        dt = 1.0 / self.session.control_hz
        steps = []
        k = 0
        prev_grip = None
        while k < len(self.actions):
            j = k
            while j + 1 < len(self.actions) and self.actions[j + 1] == self.actions[k]:
                j += 1
            mode, axes, grip = self.actions[k]
            st: dict[str, Any] = {"duration": round((j + 1 - k) * dt, 9),
                                  "mode": self.modes[mode].label}
            moving = {a: v for a, v in zip(AXES, axes) if v != 0.0}
            if moving:
                st["axes"] = moving
            if grip != prev_grip:
                st["grip"] = dict(zip(self.robots, grip))
                prev_grip = grip
            steps.append(st)
            k = j + 1
        doc: dict[str, Any] = {
            "name": name,
            "description": f"recorded with coopmanip teleop ({len(self.actions)} control steps)",
            "scene": self.session.scene,
        }
        if self.session.task != "teleop":
            doc["task"] = self.session.task
        if self.session.base_fidelity is not None:
            doc["base_fidelity"] = self.session.base_fidelity
        if self.session.grasp is not None:
            from coopmanip.controllers.grasp import check_grasp

            # the kind; a GraspConfig's other settings are not part of a script
            doc["grasp"] = check_grasp(self.session.grasp).kind
        doc.update({"localisation": self.session.localisation, "seed": self.session.seed,
                    "control_hz": self.session.control_hz,
                    "initial_mode": self.modes[self.initial_mode].label, "steps": steps})
        return doc

    def write(self, path: str | Path, trajectory: Trajectory | None = None) -> list[Path]:
        """Write the script to ``path`` (and the trajectory next to it); returns the files."""
        path = Path(path)
        if path.suffix not in (".yaml", ".yml"):
            raise ConfigError(f"--record FILE must end in .yaml, got {str(path)!r}")
        if not self.actions:
            return []
        name = path.stem
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".partial")
        tmp.write_text(dump_script(self.document(name)), encoding="utf-8")
        tmp.replace(path)
        files = [path]
        if trajectory is not None:
            csv = path.with_name(f"{name}_trajectory.csv")
            trajectory.write_csv(csv)
            files.append(csv)
        return files


@dataclass
class TeleopResult:
    """What a session did: steps run, episodes, files written, and each episode's trajectory."""

    steps: int = 0
    episodes: int = 0
    files: list[Path] = field(default_factory=list)
    trajectories: list[Trajectory] = field(default_factory=list, repr=False)
    reason: str = ""
    dataset: Any = None  # the RecordResult of --dataset, if one was written


def _episode_path(record: Path, episode: int) -> Path:
    return record if episode == 1 else record.with_name(f"{record.stem}-{episode}{record.suffix}")


def run_teleop(session: Session, make_operator: Callable[[Any], Any], *,
               record: str | Path | None = None, duration: float | None = None,
               viewer: Any = None, realtime: bool = True,
               status: Callable[[str], None] | None = None,
               initial_mode: int = 0, dataset: str | Path | None = None,
               dataset_format: str = "minari",
               dataset_label: str = "person") -> TeleopResult:
    """Drive the env with an operator until ``duration`` [s], the viewer closes or the operator
    quits.

    Args:
        session: the env settings.
        make_operator: ``env -> operator``, any :class:`~coopmanip.policies.operator.Operator`
            (a gamepad, the keyboard, a script, a trained or scripted policy); built once the
            env exists.
        record: write the session as a script (and its trajectory) to this ``.yaml`` file.
        duration: stop after this much simulated time [s], all episodes together (``None``:
            until quit).
        viewer: ``'passive'`` opens the MuJoCo viewer (the keyboard operator's keys come from
            it); ``None`` runs headless.
        realtime: pace the loop to the control rate (off: as fast as it runs).
        status: called with one line on every episode end (default: nothing).
        initial_mode: the mode id the first episode starts in (later ones start in the mode
            of the last command).
        dataset: also write the session's episodes as a dataset in this folder, as
            ``coopmanip record`` does (:mod:`coopmanip.learning.datasets`; the ``datasets``
            extra): every step's observation, the command sent, reward, termination and phase.
            The folder, format and id are checked before the session starts.
        dataset_format: ``'minari'`` or ``'lerobot'``.
        dataset_label: the operator's part of the default dataset id.
    """
    record_path = Path(record) if record is not None else None
    if record_path is not None and record_path.suffix not in (".yaml", ".yml"):
        raise ConfigError(f"--record FILE must end in .yaml, got {str(record_path)!r}")
    target = None
    if dataset is not None:
        from coopmanip.envs.teleop_env import coop_env
        from coopmanip.learning.datasets import DatasetTarget

        # the dataset stores the env's Gymnasium spec: checked on the registered env
        spec_env = session.make_env(wrap=True)
        try:
            target = DatasetTarget(dataset, dataset_format, session.task, dataset_label,
                                   coop_env(spec_env).cfg.base_fidelity)
            target.check_env(spec_env)
        finally:
            spec_env.close()
    env = session.make_env()
    robots = tuple(r.name for r in env.layout.robots)
    operator = make_operator(env)
    handle = None
    if viewer == "passive":
        from mujoco import viewer as mj_viewer

        key_cb = getattr(operator, "on_key", None)
        handle = mj_viewer.launch_passive(env.model, env.data, key_callback=key_cb)
        from coopmanip.envs.teleop_env import frame_team

        with handle.lock():
            frame_team(handle.cam, env.model, env.data)
    result = TeleopResult()
    logger = TrajectoryLogger(env)
    from coopmanip.learning.datasets import EpisodeRecorder

    episodes: list[Any] = []
    ep_rec = EpisodeRecorder(env) if target is not None else None

    # an episode starts in the mode the operator was last in (a device keeps its mode across
    # a reset); the first one in ``initial_mode``
    mode_id = int(initial_mode)
    obs: dict[str, Any] = {}

    def start_episode() -> Recorder:
        nonlocal obs
        obs, info = env.reset(seed=session.seed, options={"mode": mode_id})
        operator.reset(obs, info)
        logger.reset(info)
        if ep_rec is not None:
            ep_rec.start(obs, info, session.seed)
        result.episodes += 1
        return Recorder(session, env.modes, robots, initial_mode=mode_id)

    def end_episode(rec: Recorder, why: str) -> None:
        if ep_rec is not None:
            ep = ep_rec.finish()
            if ep is not None:
                episodes.append(ep)
        if not rec.actions:
            return
        traj = logger.trajectory()
        result.trajectories.append(traj)
        if record_path is not None:
            result.files += rec.write(_episode_path(record_path, result.episodes), traj)
        if status is not None:
            status(f"episode {result.episodes}: {len(rec.actions)} steps, {why}")

    rec = start_episode()
    sim_t = 0.0
    wall0 = time.perf_counter()
    try:
        while True:
            if duration is not None and sim_t >= duration - 1e-9:
                result.reason = "duration reached"
                break
            if handle is not None and not handle.is_running():
                result.reason = "viewer closed"
                break
            cmd: Command = operator.act(obs)
            mode_id = int(cmd.action["mode"])
            if "quit" in cmd.events:
                result.reason = "operator quit"
                break
            if "reset" in cmd.events:
                end_episode(rec, "reset by the operator")
                rec = start_episode()
                continue
            if handle is not None:
                with handle.lock():
                    obs, reward, term, trunc, info = env.step(cmd.action)
            else:
                obs, reward, term, trunc, info = env.step(cmd.action)
            if ep_rec is not None:
                ep_rec.step(cmd.action, obs, reward, term, trunc, info, tuple(cmd.events))
            rec.add(cmd.action)
            logger.step(cmd.action, info)
            result.steps += 1
            sim_t += env.control_dt
            if handle is not None:
                wall = time.perf_counter() - wall0
                extra = {"real time": f"{sim_t / max(wall, 1e-9):.2f}x",
                         "t": f"{sim_t:.1f} s"}
                if record_path is not None:
                    extra["recording"] = str(record_path)
                if info.get("mode_refused"):
                    extra["refused"] = info["mode_refused"][:80]
                if info.get("notes"):  # a scaled command (tracking fence, formation limits)
                    extra["note"] = str(info["notes"][0])[:80]
                left, right = hud_text(env.modes[mode_id], cmd.action["axes"],
                                       cmd.action["grip"], robots, extra)
                handle.set_texts((None, None, left, right))
                handle.sync()
            if realtime:
                ahead = sim_t - (time.perf_counter() - wall0)
                if ahead > 0:
                    time.sleep(ahead)
            if term or trunc:
                end_episode(rec, info.get("termination") or "truncated")
                rec = start_episode()
        end_episode(rec, result.reason)
    finally:
        operator.close()
        if handle is not None:
            handle.close()
        try:
            if target is not None and episodes:
                # written whatever ended the session: a person's episodes are not lost
                result.dataset = target.write(episodes, env, session.scene,
                                              what=f"{len(episodes)} teleoperated episode(s)")
        finally:
            env.close()
    return result


__all__ = ["Recorder", "Session", "TeleopResult", "run_teleop"]
