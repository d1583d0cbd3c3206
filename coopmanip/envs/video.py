"""Write rendered frames to an mp4 file (imageio with its bundled ffmpeg: extra ``video``)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from coopmanip.errors import ConfigError


def write_mp4(frames: Iterable[np.ndarray], path: str | Path, fps: float = 20.0) -> Path:
    """Encode (H, W, 3) uint8 frames as H.264 mp4 at ``fps``; returns the path.

    Raises :class:`ConfigError` if imageio-ffmpeg is missing (``pip install coopmanip[video]``)
    or the path does not end in ``.mp4``. The file is written to a temporary name and moved
    into place when complete, so a failure never leaves half a video behind.
    """
    path = Path(path)
    if path.suffix.lower() != ".mp4":
        raise ConfigError(f"video path must end in .mp4, got {str(path)!r}")
    try:
        import imageio.v2 as imageio
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ConfigError("writing mp4 needs imageio and imageio-ffmpeg: "
                          "pip install 'coopmanip[video]'") from exc
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".partial.mp4")
    n = 0
    with imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7,
                            macro_block_size=8) as writer:
        for frame in frames:
            writer.append_data(np.asarray(frame, dtype=np.uint8))  # type: ignore[attr-defined]
            n += 1
    if n == 0:
        tmp.unlink(missing_ok=True)
        raise ConfigError("no frames to write")
    tmp.replace(path)
    return path
