"""README's picture of the camera observations: ``MUJOCO_GL=egl python docs/camera_figure.py``
(writes ``docs/images/camera_obs.png``). The ``paper-real`` team after 2 s of carrying the
object forward in the formation mode; the observation of ``obs_mode="rgbd"`` at 192 x 144:
every camera's image, and the depth of the first wrist camera."""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import coopmanip  # noqa: E402, F401

OUT = Path(__file__).resolve().parent / "images" / "camera_obs.png"


def main(out: Path = OUT) -> Path:
    env = gym.make("coopmanip/Teleop-v0", scene="paper-real", base_fidelity="ideal",
                   obs_mode="rgbd", obs_width=192, obs_height=144, disable_env_checker=True)
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    mode = [m.id for m in u.modes if m.group == 5][0]
    for _ in range(40):
        obs, *_ = env.step({"mode": mode, "axes": np.array([0.6, 0, 0, 0, 0, 0], np.float32),
                            "grip": np.ones(2, np.int8)})
    cams = u.obs_cameras
    fig, axes = plt.subplots(1, len(cams) + 1, figsize=(3.2 * (len(cams) + 1), 2.9))
    for ax, cam in zip(axes, cams):
        ax.imshow(obs[f"rgb_{cam.replace('/', '_')}"])
        ax.set_title(f"rgb_{cam.replace('/', '_')}", fontsize=9)
    key = f"depth_{cams[0].replace('/', '_')}"
    im = axes[-1].imshow(obs[key][..., 0], cmap="viridis", vmin=0.0, vmax=1.0)
    axes[-1].set_title(f"{key} [m]", fontsize=9)
    fig.colorbar(im, ax=axes[-1], fraction=0.046)
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle('obs_mode="rgbd": paper-real, 2 s into a formation carry', fontsize=10)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    env.close()
    print(f"wrote {out}")
    return out


if __name__ == "__main__":
    main()
