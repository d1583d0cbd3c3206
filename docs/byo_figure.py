"""README's picture of the bring-your-own example: ``MUJOCO_GL=egl python docs/byo_figure.py``
(writes ``docs/images/menagerie_team.png``). The team of ``examples/menagerie_style/team.yaml``
(two Go2-like quadrupeds with ViperX-like arms, each from a base file and an arm file) 3 s
into the Carry task's group-5 carry at ``gait`` fidelity, from the camera that follows the
team."""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import imageio.v3 as iio  # noqa: E402

import coopmanip  # noqa: E402, F401
from coopmanip.policies.baselines import scripted_operator  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "images" / "menagerie_team.png"
SCENE = ROOT / "examples" / "menagerie_style" / "team.yaml"


def main(out: Path = OUT, width: int = 960, height: int = 600) -> Path:
    env = gym.make("coopmanip/Carry-v0", scene=str(SCENE), base_fidelity="gait",
                   render_mode="rgb_array", width=width, height=height,
                   disable_env_checker=True)
    obs, _ = env.reset(seed=1)
    op = scripted_operator(env)
    for _ in range(60):
        obs, *_ = env.step(op.action(obs))
    out.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(out, env.render())
    env.close()
    return out


if __name__ == "__main__":
    print(main())
