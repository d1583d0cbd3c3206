"""The SDL2 gamepad path (extra ``teleop``) with a real SDL game controller.

SDL's virtual joystick (``SDL_JoystickAttachVirtual``, SDL >= 2.0.14) is a game controller that
SDL itself enumerates, maps and reports through the same calls as a USB pad; the tests attach
one inside pygame's own SDL library, on SDL's dummy video driver, and drive it through
:class:`~coopmanip.policies.devices.SDLGamepad` and ``coopmanip teleop --device gamepad``.
"""

from __future__ import annotations

import ctypes
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

pygame = pytest.importorskip("pygame")

# SDL's game-controller order for a virtual pad of type SDL_JOYSTICK_TYPE_GAMECONTROLLER
SDL_AXES = ("leftx", "lefty", "rightx", "righty", "lefttrigger", "righttrigger")
SDL_BUTTONS = ("a", "b", "x", "y", "back", "guide", "start", "leftstick", "rightstick",
               "leftshoulder", "rightshoulder", "dpup", "dpdown", "dpleft", "dpright")

VIRTUAL_PAD = textwrap.dedent('''
    import ctypes, glob, os

    class VirtualPad:
        """An SDL virtual game controller in pygame's SDL library."""

        def __init__(self):
            import pygame
            from pygame._sdl2 import controller
            pygame.display.init()
            controller.init()
            libs = os.path.join(os.path.dirname(pygame.__file__), os.pardir, "pygame.libs")
            found = sorted(glob.glob(os.path.join(libs, "libSDL2-2*.so*")))
            self.sdl = sdl = ctypes.CDLL(found[0] if found else "libSDL2-2.0.so.0")
            sdl.SDL_JoystickAttachVirtual.restype = ctypes.c_int
            sdl.SDL_JoystickOpen.restype = ctypes.c_void_p
            sdl.SDL_JoystickSetVirtualAxis.argtypes = [ctypes.c_void_p, ctypes.c_int,
                                                       ctypes.c_int16]
            sdl.SDL_JoystickSetVirtualButton.argtypes = [ctypes.c_void_p, ctypes.c_int,
                                                         ctypes.c_uint8]
            self.index = sdl.SDL_JoystickAttachVirtual(1, 6, 15, 0)
            assert self.index >= 0, "SDL could not attach a virtual joystick"
            self.joy = sdl.SDL_JoystickOpen(self.index)
            self.axis(4, 0.0)
            self.axis(5, 0.0)

        def axis(self, i, value):
            """Sticks (0-3) in [-1, 1]; triggers (4, 5) in [0, 1], which SDL maps from the
            joystick's whole range."""
            raw = 2.0 * value - 1.0 if i >= 4 else value
            self.sdl.SDL_JoystickSetVirtualAxis(self.joy, i, max(-32768, round(raw * 32767)))

        def button(self, i, down):
            self.sdl.SDL_JoystickSetVirtualButton(self.joy, i, 1 if down else 0)
''')


def _virtual_pad():
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    ns: dict = {}
    exec(VIRTUAL_PAD, ns)  # noqa: S102  (the same class the CLI test's child process runs)
    try:
        return ns["VirtualPad"]()
    except (OSError, AssertionError) as exc:
        pytest.skip(f"SDL virtual joysticks unavailable: {exc}")


@pytest.fixture(scope="module")
def sdl_pad():
    """One virtual controller for the module (pygame caches its controller objects by device,
    so a pad closed and attached again within one process is not seen afresh)."""
    pad = _virtual_pad()
    yield pad
    pad.sdl.SDL_JoystickClose(ctypes.c_void_p(pad.joy))
    pad.sdl.SDL_JoystickDetachVirtual(pad.index)
    pygame.quit()


def test_sdl_gamepad_reads_every_axis_and_button_of_a_real_sdl_controller(sdl_pad):
    from coopmanip.policies.devices import ANALOG_INPUTS, BUTTON_INPUTS, SDLGamepad

    pad = SDLGamepad(sdl_pad.index)
    assert pad.name  # SDL's own name for the device
    idle = pad.poll()
    assert set(idle) == set(ANALOG_INPUTS) | set(BUTTON_INPUTS)
    assert all(v == 0.0 for k, v in idle.items() if k in BUTTON_INPUTS)
    for i, name in enumerate(SDL_AXES):
        for value in (1.0, -1.0, 0.5):
            if "trigger" in name and value < 0:
                continue  # triggers are 0..1
            sdl_pad.axis(i, value)
            got = pad.poll()
            assert got[name] == pytest.approx(value, abs=1e-3), (name, value, got[name])
            others = [got[n] for n in SDL_AXES if n != name and "trigger" not in n]
            assert max(map(abs, others)) < 1e-3
        sdl_pad.axis(i, 0.0)
    for i, name in enumerate(SDL_BUTTONS):
        sdl_pad.button(i, True)
        got = pad.poll()
        assert got[name] == 1.0 and sum(got[n] for n in BUTTON_INPUTS) == 1.0, name
        sdl_pad.button(i, False)
        assert pad.poll()[name] == 0.0


def test_sdl_gamepad_drives_the_team_through_the_mapping(sdl_pad):
    """Buttons cycle to the bimanual mode, a stick moves the object: read from the physics."""
    from coopmanip.controllers.modes import enumerate_modes
    from coopmanip.experiments.teleop import Session, run_teleop
    from coopmanip.policies.devices import GamepadOperator, SDLGamepad

    class Timeline:
        """Sets the real SDL device's state before each poll, then polls it through SDL."""

        def __init__(self, pad, events):
            self.pad, self.events, self.k = pad, dict(events), 0

        def poll(self):
            for kind, i, v in self.events.get(self.k, ()):
                (sdl_pad.axis if kind == "axis" else sdl_pad.button)(i, v)
            self.k += 1
            return self.pad.poll()

        def close(self):
            self.pad.close()

    a = SDL_BUTTONS.index("a")
    righty = SDL_AXES.index("righty")
    tap = [("button", a, True)]
    up = [("button", a, False)]
    events = {2: tap, 3: up, 4: tap, 5: up, 6: tap, 7: up,  # three groups on: group 4
              8: [("axis", righty, -1.0)], 28: [("axis", righty, 0.0)]}
    backend = Timeline(SDLGamepad(sdl_pad.index), events)
    modes = enumerate_modes("fixed-pair")
    seen: list[str] = []
    heights: list[float] = []

    def make(env):
        op = GamepadOperator(env.modes, ("r1", "r2"), backend)
        act = op.act

        def watched(*args, **kw):
            out = act(*args, **kw)
            seen.append(modes[int(out.action["mode"])].label)
            heights.append(float(env.data.xpos[env.model.body(env.layout.object_body).id][2]))
            return out

        op.act = watched
        return op

    session = Session(scene="fixed-pair", localisation="ground-truth", seed=0)
    res = run_teleop(session, make, duration=2.0, realtime=False)
    assert res.steps == 40
    assert seen[1] == modes[0].label and "4 bimanual r1+r2" in seen[8:]
    # full stick up for 1 s at 0.1 m/s raises the object by about 10 cm (ground truth)
    assert np.max(heights) - heights[8] > 0.06


def test_teleop_cli_with_a_connected_sdl_gamepad(tmp_path):
    """``coopmanip teleop --device gamepad --headless`` in its own process, a pad connected and
    its left stick held forward: the recorded session carries the stick."""
    record = tmp_path / "pad.yaml"
    code = VIRTUAL_PAD + textwrap.dedent(f'''
        pad = VirtualPad()
        pad.axis(1, -1.0)  # left stick forward (SDL's y is down)
        from coopmanip.cli import main
        raise SystemExit(main(["teleop", "--device", "gamepad", "--headless", "--fast",
                               "--scene", "fixed-pair", "--localisation", "ground-truth",
                               "--duration", "1.0", "--record", {str(record)!r}]))
    ''')
    env = dict(os.environ, SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy",
               OPENBLAS_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, timeout=300)
    if "could not attach" in proc.stderr:
        pytest.skip("SDL virtual joysticks unavailable")
    assert proc.returncode == 0, proc.stdout[-1500:] + proc.stderr[-3000:]
    assert "gamepad: " in proc.stdout and "20 control steps" in proc.stdout
    import yaml

    script = yaml.safe_load(record.read_text())
    # left stick forward is the x axis at full stick (the deadzone rescales to exactly 1)
    assert script["steps"][0]["axes"] == {"x": 1.0}
