"""The course of a BipedalWalker episode: which obstacle lies where, read without changing the
env.

Gymnasium's BipedalWalker builds its terrain at every reset (``_generate_terrain`` in
``gymnasium/envs/box2d/bipedal_walker.py``): 200 points ``terrain_x``/``terrain_y``, one
``TERRAIN_STEP`` apart, and Box2D bodies: the ground's edges and, on Hardcore, one polygon per
stump, stair step and pit wall. The env keeps the points and the bodies, but not which kind
of stretch (grass, stump, stairs, pit) each point belongs to: that is a local variable of
``_generate_terrain``. :func:`replay_course` repeats ``_generate_terrain``'s random draws, in
the same order, from a generator seeded as ``env.reset(seed=seed)`` seeds the env's (it is
the terrain's first use of it), and so recovers the kind at every terrain point with the
obstacles' sizes. :func:`course_problems` compares a replay with the env's own points and
obstacle polygons, so a Gymnasium that builds its terrain differently is refused, not
misread.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gymnasium.envs.box2d.bipedal_walker import (
    LEG_H,
    SCALE,
    TERRAIN_GRASS,
    TERRAIN_HEIGHT,
    TERRAIN_LENGTH,
    TERRAIN_STARTPAD,
    TERRAIN_STEP,
)
from gymnasium.utils import seeding

# The env's states, in its numbering (GRASS, STUMP, STAIRS, PIT = range(4)).
KINDS = ("grass", "stump", "stairs", "pit")
GRASS, STUMP, STAIRS, PIT = range(4)
OBSTACLE_KINDS = KINDS[1:]
START_X = TERRAIN_STEP * TERRAIN_STARTPAD / 2  # the hull's x at reset
FINISH_X = (TERRAIN_LENGTH - TERRAIN_GRASS) * TERRAIN_STEP  # beyond it the episode ends
# How far the walker reaches from its hull's centre: the hull's rear (30 of its 64 units
# lie behind the centre) and, ahead, the front of the hull (34) plus a leg's two segments.
HULL_REAR = 30 / SCALE
REACH_AHEAD = 34 / SCALE + 2 * LEG_H

Polygon = tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class Obstacle:
    """One obstacle: its kind, the terrain points it spans and the polygons the env builds."""

    number: int  # 1, 2, ... along the course
    kind: str  # stump, stairs or pit
    first: int  # the first terrain point of its stretch
    last: int  # the last one
    size: str  # "1 high", "2 high"; "up, 3 steps", "down, 4 steps"; "3 wide", "4 wide"
    polygons: tuple[Polygon, ...]

    @property
    def x_start(self) -> float:
        return self.first * TERRAIN_STEP

    @property
    def x_end(self) -> float:
        return (self.last + 1) * TERRAIN_STEP


@dataclass(frozen=True)
class Course:
    """The terrain of one reset: its points, the kind of each and its obstacles."""

    seed: int
    hardcore: bool
    x: np.ndarray  # terrain_x
    y: np.ndarray  # terrain_y
    kinds: np.ndarray  # index into KINDS, one per terrain point
    obstacles: tuple[Obstacle, ...]

    def kind_under(self, x: float) -> str:
        """The kind of the stretch below ``x`` (grass beyond either end)."""
        i = int(np.floor(x / TERRAIN_STEP))
        return KINDS[int(self.kinds[i])] if 0 <= i < len(self.kinds) else "grass"

    def ahead(self, x: float) -> Obstacle | None:
        """The obstacle a walker whose hull is centred at ``x`` is at: the first one not yet
        behind the hull's rear, if it begins within the walker's reach ahead; else None."""
        for ob in self.obstacles:
            if ob.x_end > x - HULL_REAR:
                return ob if ob.x_start < x + REACH_AHEAD else None
        return None

    def passed(self, x: float) -> list[Obstacle]:
        """The obstacles wholly behind the rear of a hull centred at ``x``."""
        return [ob for ob in self.obstacles if ob.x_end <= x - HULL_REAR]

    @staticmethod
    def fraction(x: float) -> float:
        """How far ``x`` is from the start to the finish line, as a fraction (1: finished)."""
        return (x - START_X) / (FINISH_X - START_X)


def _box(x0: float, y0: float, x1: float, y1: float) -> Polygon:
    """The env's vertex order: (x0, y0), (x1, y0), (x1, y1), (x0, y1)."""
    return ((x0, y0), (x1, y0), (x1, y1), (x0, y1))


def _obstacle_polygons(state: int, x: float, y: float, draw) -> tuple[tuple, int, tuple]:
    """The draws ``_generate_terrain`` makes where an obstacle begins, in its order:
    (polygons, counter, (size, extra state for the following points))."""
    step = TERRAIN_STEP
    if state == PIT:
        width = int(draw("integers", 3, 5))
        wall = _box(x, y, x + step, y - 4 * step)
        far = tuple((px + step * width, py) for px, py in wall)
        return (wall, far), width + 2, (f"{width} wide", None)
    if state == STUMP:
        height = int(draw("integers", 1, 3))
        return (_box(x, y, x + height * step, y + height * step),), height, (f"{height} high", None)
    direction = +1 if draw("random") > 0.5 else -1  # STAIRS
    width = int(draw("integers", 4, 5))
    steps = int(draw("integers", 3, 5))
    polygons = tuple(
        _box(x + s * width * step, y + s * direction * step,
             x + (1 + s) * width * step, y + (-1 + s * direction) * step)
        for s in range(steps)
    )
    size = f"{'up' if direction > 0 else 'down'}, {steps} steps"
    return polygons, steps * width, (size, (direction, width, steps))


def replay_course(seed: int, hardcore: bool = True) -> Course:
    """The course ``env.reset(seed=seed)`` builds, with the kind of every terrain point:
    ``_generate_terrain``'s state machine and draws, repeated in its order."""
    rng, _ = seeding.np_random(seed)

    def draw(method: str, *args):
        return getattr(rng, method)(*args)

    state, velocity, y = GRASS, 0.0, TERRAIN_HEIGHT
    counter, oneshot = TERRAIN_STARTPAD, False
    stairs, original_y = (0, 0, 0), 0.0
    xs, ys, kinds, found = [], [], [], []
    for i in range(TERRAIN_LENGTH):
        x = i * TERRAIN_STEP
        xs.append(x)
        kinds.append(state)
        if state == GRASS and not oneshot:
            velocity = 0.8 * velocity + 0.01 * np.sign(TERRAIN_HEIGHT - y)
            if i > TERRAIN_STARTPAD:
                velocity += rng.uniform(-1, 1) / SCALE
            y += velocity
        elif state != GRASS and oneshot:
            polygons, counter, (size, extra) = _obstacle_polygons(state, x, y, draw)
            stairs = extra or stairs
            original_y = y
            found.append((KINDS[state], i, size, polygons))
        elif state == PIT:
            y = original_y - (4 * TERRAIN_STEP if counter > 1 else 0)
        elif state == STAIRS:
            direction, width, steps = stairs
            n = (steps * width - counter - direction) / width
            y = original_y + (n * direction) * TERRAIN_STEP
        oneshot = False
        ys.append(y)
        counter -= 1
        if counter == 0:
            counter = rng.integers(TERRAIN_GRASS // 2, TERRAIN_GRASS)
            state = int(rng.integers(1, len(KINDS))) if state == GRASS and hardcore else GRASS
            oneshot = True
    kinds_array = np.array(kinds, dtype=np.int8)
    obstacles = tuple(
        Obstacle(n, kind, first, _stretch_end(kinds_array, first), size, polygons)
        for n, (kind, first, size, polygons) in enumerate(found, start=1)
    )
    return Course(seed, hardcore, np.array(xs), np.array(ys), kinds_array, obstacles)


def _stretch_end(kinds: np.ndarray, first: int) -> int:
    """The last point of the stretch of one kind that begins at ``first``."""
    end = first
    while end + 1 < len(kinds) and kinds[end + 1] == kinds[first]:
        end += 1
    return end


def env_polygons(env) -> list[Polygon]:
    """The obstacle polygons of an env's current terrain (its static polygon bodies; the
    ground itself is edges), in world coordinates."""
    polygons = []
    for body in env.unwrapped.terrain:
        for fixture in body.fixtures:
            vertices = getattr(fixture.shape, "vertices", None)
            if vertices is not None and len(vertices) > 2:
                polygons.append(tuple((float(vx), float(vy)) for vx, vy in
                                      (body.transform * v for v in vertices)))
    return polygons


def _same_polygons(a: list[Polygon], b: list[Polygon], tol: float = 1e-4) -> bool:
    """The same polygons in any order, vertices within ``tol`` (Box2D keeps them as 32-bit
    floats: 1e-4 units is 1/300 of a pixel)."""
    if len(a) != len(b):
        return False

    def key(p: Polygon) -> np.ndarray:  # vertices in a fixed order: by x, then y
        v = np.asarray(p, dtype=float)
        return v[np.lexsort((v[:, 1].round(2), v[:, 0].round(2)))]

    left = sorted((key(p) for p in a), key=lambda v: tuple(v.mean(axis=0).round(2)))
    right = sorted((key(p) for p in b), key=lambda v: tuple(v.mean(axis=0).round(2)))
    return all(x.shape == y.shape and np.allclose(x, y, rtol=0, atol=tol)
               for x, y in zip(left, right, strict=True))


def course_problems(course: Course, env) -> list[str]:
    """How the env's terrain (after ``reset(seed=course.seed)``) differs from the replay:
    its points and its obstacle polygons. Empty when they agree."""
    base = env.unwrapped
    problems = []
    if bool(base.hardcore) != course.hardcore:
        problems.append(f"the env's hardcore is {base.hardcore}, the replay's {course.hardcore}")
    if not np.array_equal(np.asarray(base.terrain_x), course.x):
        problems.append("terrain_x differs")
    if not np.array_equal(np.asarray(base.terrain_y), course.y):
        problems.append("terrain_y differs")
    ours = [p for ob in course.obstacles for p in ob.polygons]
    theirs = env_polygons(env)
    if not _same_polygons(theirs, ours):
        problems.append(f"obstacle polygons differ ({len(theirs)} in the env, {len(ours)} "
                        "replayed)")
    return problems


class CourseMismatch(RuntimeError):
    """The env's terrain is not the one :func:`replay_course` rebuilds (another Gymnasium)."""


def course_of(env, seed: int) -> Course:
    """The course of ``env`` just reset with ``seed``, checked against the env's terrain."""
    course = replay_course(seed, bool(env.unwrapped.hardcore))
    problems = course_problems(course, env)
    if problems:
        raise CourseMismatch(f"the terrain replay disagrees with the env after reset(seed={seed}): "
                             f"{'; '.join(problems)}; this Gymnasium builds its terrain "
                             "differently from the one algos/tools/terrain.py follows")
    return course
