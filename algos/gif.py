"""An episode as an animated GIF, with memory bounded by what the GIF shows.

Frames are subsampled while the episode runs: every step is rendered (an env's drawing can
depend on how often it was drawn: BipedalWalker's lidar rays advance per render call), but
only every ``every``-th frame is kept, scaled down and converted to a 256-colour palette at
once (one byte per pixel, as the GIF stores it), so an episode never holds its full-size RGB
frames. The GIF is byte for byte the one Pillow writes from all the full-size RGB frames
subsampled afterwards (the same conversion, done earlier).
"""

from __future__ import annotations

from pathlib import Path

from PIL import Image


class GifRecorder:
    """Collects an episode's frames for :func:`algos.rollout.evaluate_policy`: call
    :meth:`capture` after every env step; :meth:`save` writes the GIF."""

    def __init__(self, every: int = 2, width: int | None = None) -> None:
        if every <= 0 or (width is not None and width <= 0):
            raise ValueError(f"every and width must be positive, got {every} and {width}")
        self.every, self.width = every, width
        self.steps = 0  # env steps seen (the episode's length)
        self.frames: list[Image.Image] = []  # the kept frames, palette images

    def capture(self, env) -> None:
        """Render one env step; keep its frame if it is every ``every``-th (the 1st, the
        ``every + 1``-th, ...)."""
        frame = env.render()
        self.steps += 1
        if (self.steps - 1) % self.every == 0:
            self.frames.append(self._convert(frame))

    def _convert(self, frame) -> Image.Image:
        image = Image.fromarray(frame)
        if self.width is not None and image.width > self.width:
            height = round(image.height * self.width / image.width)
            image = image.resize((self.width, height), Image.Resampling.LANCZOS)
        # What Pillow's GIF writer does to an RGB frame, done now to hold 1 byte per pixel.
        return image.convert("P", palette=Image.Palette.ADAPTIVE)

    def save(self, path: Path, fps: int = 50) -> None:
        """The kept frames as a looping GIF playing at the episode's speed (``fps`` env
        steps per second)."""
        if not self.frames:
            raise ValueError("no frames captured")
        path.parent.mkdir(parents=True, exist_ok=True)
        first, *rest = self.frames
        first.save(path, save_all=True, append_images=rest,
                   duration=int(1000 * self.every / fps), loop=0, optimize=True)
