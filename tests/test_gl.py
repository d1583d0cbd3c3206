"""The GL backend default and the window check, per platform; headless envs in a child process."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from coopmanip._gl import has_display, set_default_gl, window_problem


@pytest.mark.parametrize("platform", ["darwin", "win32", "cygwin"])
def test_no_egl_default_where_there_is_no_egl(platform):
    env: dict[str, str] = {}
    assert set_default_gl(env, platform) is None
    assert env == {}
    assert has_display(env, platform) and window_problem(env, platform) == ""


def test_egl_default_on_headless_linux_only_and_never_over_the_users_choice():
    env: dict[str, str] = {}
    assert set_default_gl(env, "linux") == "egl" and env == {"MUJOCO_GL": "egl"}
    for shown in ({"DISPLAY": ":0"}, {"WAYLAND_DISPLAY": "wayland-0"}):
        env = dict(shown)
        assert set_default_gl(env, "linux") is None and env == shown
    env = {"MUJOCO_GL": "osmesa"}
    assert set_default_gl(env, "linux") is None and env == {"MUJOCO_GL": "osmesa"}


def test_window_problem_names_the_missing_display_or_the_offscreen_backend():
    assert "DISPLAY" in window_problem({}, "linux")
    assert "MUJOCO_GL=egl" in window_problem({"DISPLAY": ":0", "MUJOCO_GL": "egl"}, "linux")
    assert "MUJOCO_GL=osmesa" in window_problem({"MUJOCO_GL": "osmesa"}, "darwin")
    assert window_problem({"DISPLAY": ":0"}, "linux") == ""
    assert window_problem({"DISPLAY": ":0", "MUJOCO_GL": "glfw"}, "linux") == ""


def _child(code: str, **env_changes: str | None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items()
           if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MUJOCO_GL")}
    env["OPENBLAS_NUM_THREADS"] = "1"
    env.update({k: v for k, v in env_changes.items() if v is not None})
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env,
                          capture_output=True, text=True, timeout=600)


HEADLESS = """
    import os, sys
    import gymnasium as gym
    import coopmanip
    from coopmanip.errors import ConfigError

    print("MUJOCO_GL", os.environ.get("MUJOCO_GL"))
    try:
        gym.make("coopmanip/Teleop-v0", scene="fixed-pair", base_fidelity="ideal",
                 render_mode="human")
    except ConfigError as exc:
        print("REFUSED", exc)
    else:
        print("BUILT")
    env = gym.make("coopmanip/Teleop-v0", scene="fixed-pair", base_fidelity="ideal")
    print("MODES", env.unwrapped.metadata["render_modes"])
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the headless case is Linux's")
def test_human_render_mode_without_a_display_is_a_typed_error_at_make():
    proc = _child(HEADLESS)  # DISPLAY, WAYLAND_DISPLAY and MUJOCO_GL unset
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = proc.stdout
    assert "MUJOCO_GL egl" in out  # import coopmanip chose EGL on headless Linux
    refused = [line for line in out.splitlines() if line.startswith("REFUSED")]
    assert refused, out
    assert "rgb_array" in refused[0] and "DISPLAY" in refused[0]
    assert "MODES ['rgb_array']" in out
    # with a display but an offscreen backend, the window cannot open either
    proc = _child(HEADLESS, DISPLAY=":99", MUJOCO_GL="egl")
    assert proc.returncode == 0, proc.stderr[-2000:]
    refused = [line for line in proc.stdout.splitlines() if line.startswith("REFUSED")]
    assert refused and "MUJOCO_GL=egl" in refused[0], proc.stdout


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the headless case is Linux's")
def test_gymnasium_check_env_with_its_render_check_passes_headless():
    proc = _child("""
        import gymnasium as gym
        from gymnasium.utils.env_checker import check_env
        import coopmanip

        env = gym.make("coopmanip/Teleop-v0", scene="fixed-pair", base_fidelity="ideal")
        try:
            check_env(env.unwrapped)  # the default: render modes checked too
        except Exception as exc:
            if "gl" in str(exc).lower():
                print("NO-GL", exc)
                raise SystemExit(0)
            raise
        print("CHECKED")
    """)
    if "NO-GL" in proc.stdout:
        pytest.skip(f"offscreen rendering unavailable: {proc.stdout[-300:]}")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "CHECKED" in proc.stdout
