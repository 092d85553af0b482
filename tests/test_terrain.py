"""The obstacle kinds of algos.tools.terrain against Gymnasium's own terrain: its points and the
polygons it builds at reset, classified by their shape alone."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.box2d.bipedal_walker import TERRAIN_STEP

from algos.tools import terrain
from algos.tools.terrain import (
    FINISH_X,
    HULL_REAR,
    REACH_AHEAD,
    START_X,
    Course,
    CourseMismatch,
    Obstacle,
    course_of,
    course_problems,
    env_polygons,
    replay_course,
)

SEEDS = range(40)


@pytest.fixture(scope="module")
def hardcore():
    env = gym.make("BipedalWalkerHardcore-v3")
    yield env
    env.close()


def shape_kind(polygon) -> str:
    """An env polygon's kind from its size in terrain steps: a stump is a square 1 or 2
    steps high, a stair step 4 wide and 1 high, a pit wall 1 wide and 4 deep."""
    v = np.asarray(polygon)
    width, height = np.ptp(v, axis=0) / TERRAIN_STEP
    size = (round(width, 3), round(height, 3))
    return {(1, 1): "stump", (2, 2): "stump", (4, 1): "stairs", (1, 4): "pit"}[size]


@pytest.mark.parametrize("seed", SEEDS)
def test_the_env_polygons_lie_in_replayed_obstacles_of_their_own_kind(hardcore, seed):
    hardcore.reset(seed=seed)
    course = replay_course(seed)
    polygons = env_polygons(hardcore)
    assert polygons and course.obstacles
    hits = {ob.number: 0 for ob in course.obstacles}
    for polygon in polygons:
        x_low, x_high = min(x for x, _ in polygon), max(x for x, _ in polygon)
        # (stairs begun near the end run past the terrain's last point, beyond the finish)
        inside = [ob for ob in course.obstacles if ob.x_start - 1e-4 <= x_low
                  and (x_high <= ob.x_end + 1e-4 or ob.last == len(course.kinds) - 1)]
        assert len(inside) == 1, (seed, polygon)
        assert inside[0].kind == shape_kind(polygon), (seed, polygon)
        hits[inside[0].number] += 1
    # Every replayed obstacle is built by the env: a stump one box, a pit its two walls,
    # stairs one box per step.
    for ob in course.obstacles:
        steps = int(ob.size.split(", ")[1].split()[0]) if ob.kind == "stairs" else None
        expected = {"stump": 1, "pit": 2, "stairs": steps}[ob.kind]
        assert hits[ob.number] == expected, (seed, ob)


@pytest.mark.parametrize("seed", SEEDS)
def test_the_replay_rebuilds_the_env_terrain_points_exactly(hardcore, seed):
    hardcore.reset(seed=seed)
    course = replay_course(seed)
    assert course_problems(course, hardcore) == []
    base = hardcore.unwrapped
    assert np.array_equal(course.y, np.asarray(base.terrain_y))
    # The env's own points show each kind: a pit's floor is 4 steps down between its walls,
    # a stump's stretch is flat, stairs climb or fall by one step per 4 points.
    y = np.asarray(base.terrain_y)
    for ob in course.obstacles:
        stretch = y[ob.first:ob.last + 1]
        if ob.last == len(y) - 1:
            continue  # cut off by the terrain's end (past the finish line)
        if ob.kind == "pit":
            width = int(ob.size.split()[0])
            assert np.allclose(stretch[1:width + 1], y[ob.first] - 4 * TERRAIN_STEP)
            assert np.isclose(stretch[-1], y[ob.first])
        elif ob.kind == "stump":
            assert np.all(stretch == stretch[0])
        else:
            rise = np.diff(stretch)
            assert np.all(np.sign(rise[rise != 0]) == (1 if ob.size.startswith("up") else -1))
        assert course.kinds[ob.first - 1] == 0 and course.kinds[ob.last + 1] == 0  # grass around


def test_every_kind_and_size_turns_up_in_a_few_hundred_courses():
    sizes = {(ob.kind, ob.size) for seed in range(60) for ob in replay_course(seed).obstacles}
    assert sizes == {("stump", "1 high"), ("stump", "2 high"), ("pit", "3 wide"),
                     ("pit", "4 wide"), ("stairs", "up, 3 steps"), ("stairs", "up, 4 steps"),
                     ("stairs", "down, 3 steps"), ("stairs", "down, 4 steps")}


def test_the_normal_walker_has_grass_only():
    env = gym.make("BipedalWalker-v3")
    for seed in range(5):
        env.reset(seed=seed)
        course = course_of(env, seed)
        assert course.obstacles == () and not course.kinds.any()
    env.close()


def test_another_terrain_is_refused(hardcore):
    hardcore.reset(seed=5)
    problems = course_problems(replay_course(6), hardcore)
    assert "terrain_y differs" in problems
    with pytest.raises(CourseMismatch, match="reset\\(seed=6\\)"):
        course_of(hardcore, 6)
    assert course_of(hardcore, 5).seed == 5  # the right seed passes
    assert course_problems(replay_course(5, hardcore=False), hardcore)[0].startswith("the env's")


def test_a_generator_drawing_one_more_time_is_caught(hardcore, monkeypatch):
    """A replay one draw out of step (e.g. a Gymnasium that adds a draw) disagrees."""
    real = terrain.seeding.np_random

    def shifted(seed):
        rng, s = real(seed)
        rng.random()
        return rng, s

    hardcore.reset(seed=3)
    monkeypatch.setattr(terrain.seeding, "np_random", shifted)
    assert course_problems(replay_course(3), hardcore)


def _course(obstacles) -> Course:
    kinds = np.zeros(200, dtype=np.int8)
    for ob in obstacles:
        kinds[ob.first:ob.last + 1] = terrain.KINDS.index(ob.kind)
    return Course(0, True, np.arange(200) * TERRAIN_STEP, np.zeros(200), kinds, tuple(obstacles))


def test_the_obstacle_at_a_position_is_the_first_not_behind_the_hull_within_reach():
    stump = Obstacle(1, "stump", 30, 31, "2 high", ())
    pit = Obstacle(2, "pit", 40, 45, "4 wide", ())
    course = _course([stump, pit])
    assert course.ahead(stump.x_start - REACH_AHEAD - 0.01) is None  # out of reach
    assert course.ahead(stump.x_start - REACH_AHEAD + 0.01) is stump
    assert course.ahead(stump.x_end + HULL_REAR - 0.01) is stump  # its rear still over it
    assert course.passed(stump.x_end + HULL_REAR - 0.01) == []
    assert course.passed(stump.x_end + HULL_REAR + 0.01) == [stump]
    assert course.ahead(stump.x_end + HULL_REAR + 0.01) is pit  # pit within reach
    assert course.ahead(pit.x_end + HULL_REAR + 0.01) is None
    assert course.passed(pit.x_end + HULL_REAR + 0.01) == [stump, pit]
    assert course.kind_under(stump.x_start) == "stump"
    assert course.kind_under(stump.x_start - 1e-6) == "grass"
    assert course.kind_under(pit.x_end - 1e-6) == "pit" and course.kind_under(pit.x_end) == "grass"
    assert course.kind_under(-1.0) == course.kind_under(1e6) == "grass"


def test_the_course_fraction_runs_from_the_start_to_the_finish_line():
    assert Course.fraction(START_X) == 0.0 and Course.fraction(FINISH_X) == 1.0
    assert Course.fraction((START_X + FINISH_X) / 2) == pytest.approx(0.5)
