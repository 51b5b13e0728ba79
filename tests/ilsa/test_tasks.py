import numpy as np
import pytest

from ilsa.exceptions import UnknownNameError
from ilsa.geometry import Box, matrix_to_rpy, rpy_to_matrix, wrap_angle
from ilsa.state import SLICES, STATE_DIM, action_to_delta, build_state, delta_to_action
from ilsa.tasks import TASKS, Layout, Progress, WorldState, get_task
from ilsa.tasks.cereal import POUR_HOLD_S


def test_unknown_task_error_lists_the_valid_names():
    with pytest.raises(UnknownNameError, match=r"^unknown task 'soup'; valid: cereal, pill$"):
        get_task("soup")


@pytest.mark.parametrize("name", ["cereal", "pill"])
def test_layouts_are_deterministic_per_seed_and_differ_across_seeds(name):
    task = get_task(name)
    a, b = task.sample_layouts(7, 5), task.sample_layouts(7, 5)
    assert [x.to_dict() for x in a] == [x.to_dict() for x in b]
    assert a[0].objects != a[1].objects
    assert task.sample_layouts(8, 1)[0].objects != a[0].objects


@pytest.mark.parametrize("name", ["cereal", "pill"])
def test_pretraining_layouts_spread_over_the_workspace_without_overlapping(name):
    from ilsa.tasks.base import WORKSPACE_X, WORKSPACE_Y
    from ilsa.tasks.cereal import BOWL_RADIUS, CUP_HALF_HEIGHT, CUP_RADIUS, PRETRAIN_GAP
    from ilsa.tasks.pill import BOTTLE_HALF_HEIGHT, BOTTLE_RADIUS, HOUSING_HALF

    task = get_task(name)
    lays = task.sample_layouts(11, 200, pretraining=True)
    assert [x.to_dict() for x in lays] == [x.to_dict() for x in task.sample_layouts(11, 200, pretraining=True)]
    assert [x.to_dict() for x in task.sample_layouts(11, 3)] != [x.to_dict() for x in lays[:3]]
    moved = np.array([lay.obj(task.object_names[1]) for lay in lays])  # the bowl / the bottle
    assert WORKSPACE_X[0] <= moved[:, 0].min() and moved[:, 0].max() <= WORKSPACE_X[1]
    assert WORKSPACE_Y[0] <= moved[:, 1].min() and moved[:, 1].max() <= WORKSPACE_Y[1]
    assert np.ptp(moved[:, 0]) > 0.3 and np.ptp(moved[:, 1]) > 0.5 and np.ptp(moved[:, 2]) > 0.1
    for lay in lays:
        if name == "cereal":
            cup, bowl = lay.obj("cup"), lay.obj("bowl")
            assert cup[2] == CUP_HALF_HEIGHT
            if bowl[2] < 2 * CUP_HALF_HEIGHT + 0.03:  # as low as the cup: side by side
                assert np.hypot(*(bowl - cup)[:2]) >= CUP_RADIUS + BOWL_RADIUS + PRETRAIN_GAP
        else:
            b, housing = lay.obj("bottle"), task.obstacles(lay)
            if b[2] - BOTTLE_HALF_HEIGHT < 2 * HOUSING_HALF[2] - 1e-9:  # below the top: beside it
                assert not any(o.inflated(BOTTLE_RADIUS).contains(b) for o in housing), lay.seed
            hx, hy, _ = lay.objects["housing"]
            over = abs(b[0] - hx) <= HOUSING_HALF[0] + BOTTLE_RADIUS and abs(b[1] - hy) <= HOUSING_HALF[1] + BOTTLE_RADIUS
            if over:  # any part of it over the housing: it stands wholly on the top
                assert housing_top_holds(lay), lay.seed
    if name == "pill":  # the study scene's bottle, standing on the housing's top, is covered too
        on_top = [lay for lay in lays if housing_top_holds(lay)]
        assert 0.1 * len(lays) <= len(on_top) <= 0.4 * len(lays)


def housing_top_holds(lay):
    """True if the pill layout's bottle stands on the drawer housing's top, wholly over it."""
    from ilsa.tasks.pill import BOTTLE_HALF_HEIGHT, BOTTLE_RADIUS, HOUSING_HALF

    b, (hx, hy, _) = lay.obj("bottle"), lay.objects["housing"]
    over = abs(b[0] - hx) <= HOUSING_HALF[0] - BOTTLE_RADIUS and abs(b[1] - hy) <= HOUSING_HALF[1] - BOTTLE_RADIUS
    return over and abs(b[2] - (2 * HOUSING_HALF[2] + BOTTLE_HALF_HEIGHT)) < 1e-9


def test_every_study_pill_layout_has_its_bottle_on_the_housing_top():
    assert all(housing_top_holds(lay) for lay in get_task("pill").sample_layouts(5, 50))


@pytest.mark.parametrize("name", ["cereal", "pill"])
def test_layout_round_trips_through_a_dict(name):
    layout = get_task(name).sample_layouts(3, 1)[0]
    assert Layout.from_dict(layout.to_dict()) == layout


@pytest.mark.parametrize("name", ["cereal", "pill"])
def test_straight_lines_between_targets_hit_an_obstacle_on_most_layouts(name):
    """The premise: obstacle-unaware straight lines run into the shelf / the drawer housing."""
    task = get_task(name)
    hits = 0
    layouts = task.sample_layouts(0, 40)
    for layout in layouts:
        targets = [p.target_pos for p in task.phases(layout)]
        # the transport leg: cereal cup -> pour pose; pill pulled handle -> bottle
        a, b = (targets[0], targets[1]) if name == "cereal" else (targets[1], targets[2])
        hits += any(o.segment_hits(a, b) for o in task.obstacles(layout))
    assert hits == len(layouts)


@pytest.mark.parametrize("name", ["cereal", "pill"])
def test_safe_route_avoids_every_obstacle(name):
    task = get_task(name)
    for layout in task.sample_layouts(1, 30):
        pos = np.asarray(layout.start_pos)
        for k, phase in enumerate(task.phases(layout)):
            pts = [pos, *task.safe_route(layout, k, pos), phase.target_pos]
            for a, b in zip(pts[:-1], pts[1:]):
                # the last leg of a placing phase ends inside the drawer, which is the goal
                obstacles = [o for o in task.obstacles(layout) if not (o.name == "drawer" and b is pts[-1])]
                # the drawer is closed while reaching for the handle
                if name == "pill" and k == 0:
                    obstacles = [o for o in task.obstacles(layout, drawer_opening=0.0) if o.name != "drawer"]
                assert not any(o.segment_hits(a, b) for o in obstacles), (name, layout.seed, k)
            pos = phase.target_pos


def test_cereal_reach_route_goes_to_the_clearance_line_in_front_of_the_shelf():
    """From a start in front of the line 10 cm before the shelf's front edge, the reach goes down
    and forward to that line at the cup's height (not straight down first), then in."""
    from ilsa.tasks.cereal import CLEARANCE_LINE, SHELF_HALF

    task = get_task("cereal")
    checked = 0
    for layout in task.sample_layouts(3, 40):
        start = np.asarray(layout.start_pos)
        out_x = layout.objects["shelf"][0] - SHELF_HALF[0] - CLEARANCE_LINE
        route = task.safe_route(layout, 0, start)
        if start[0] < out_x - 0.01 and route:
            (via,) = route
            np.testing.assert_allclose(via, [out_x, layout.obj("cup")[1], layout.obj("cup")[2]])
            checked += 1
    assert checked >= 10


def test_box_segment_test_matches_hand_cases():
    box = Box("b", (0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    assert box.segment_hits(np.array([-2, 0, 0]), np.array([2, 0, 0]))
    assert not box.segment_hits(np.array([-2, 2, 0]), np.array([2, 2, 0]))
    assert not box.segment_hits(np.array([-3, 0, 0]), np.array([-2, 0, 0]))
    assert box.segment_hits(np.array([0.5, 0.5, 0.5]), np.array([0.6, 0.6, 0.6]))
    assert box.inflated(0.5).contains(np.array([1.4, 0, 0]))


def test_rpy_matrix_round_trip_and_known_rotation():
    rng = np.random.default_rng(0)
    for _ in range(20):
        rpy = rng.uniform([-3, -1.4, -3], [3, 1.4, 3])
        np.testing.assert_allclose(matrix_to_rpy(rpy_to_matrix(rpy)), rpy, atol=1e-9)
    # roll -2 rad tips the tool's z axis toward +y (the cereal pour)
    z = rpy_to_matrix([-2.0, 0, 0])[:, 2]
    np.testing.assert_allclose(z, [0, np.sin(2.0), np.cos(2.0)], atol=1e-12)
    assert wrap_angle(3 * np.pi / 2) == pytest.approx(-np.pi / 2)


def test_state_vector_layout():
    task = get_task("pill")
    layout = task.sample_layouts(0, 1)[0]
    phases = task.phases(layout)
    s = build_state(task, layout, phases, 2, np.array([1, 2, 3.0]), np.array([0.1, 0.2, 0.3]), 1.0)
    assert s.shape == (STATE_DIM,)
    np.testing.assert_allclose(s[SLICES["ee_pos"]], [1, 2, 3])
    np.testing.assert_allclose(s[SLICES["target_pos"]], phases[2].target_pos, rtol=1e-6)
    np.testing.assert_array_equal(s[SLICES["phase"]], [0, 0, 1, 0])
    np.testing.assert_allclose(s[SLICES["obj_b"]], layout.obj("bottle"), rtol=1e-6)


def test_action_scaling_round_trips_and_clips():
    a = np.array([0.5, -1.0, 0.2, 0.1, 0.0, -0.3])
    dpos, drpy = action_to_delta(a)
    np.testing.assert_allclose(delta_to_action(dpos, drpy), a, rtol=1e-6)
    dpos, _ = action_to_delta(np.array([3.0, 0, 0, 0, 0, 0]))
    assert dpos[0] == pytest.approx(0.005)


def _world(task_layout_obj, **kw):
    base = dict(ee_pos=np.zeros(3), ee_rpy=np.zeros(3), gripper=1.0, grasped=None, objects={}, dt=0.05)
    base.update(kw)
    return WorldState(**base)


def test_cereal_progress_needs_grasp_then_reach_then_a_held_pour():
    task = get_task("cereal")
    layout = task.sample_layouts(0, 1)[0]
    pour = task.pour_pos(layout)
    p = task.update_progress(layout, Progress(), _world(None, grasped=None))
    assert p.phase == 0
    p = task.update_progress(layout, p, _world(None, grasped="cup"))
    assert p.phase == 1
    p = task.update_progress(layout, p, _world(None, grasped="cup", ee_pos=pour + 0.1))
    assert p.phase == 1
    p = task.update_progress(layout, p, _world(None, grasped="cup", ee_pos=pour))
    assert p.phase == 2
    rolled = dict(grasped="cup", ee_pos=pour, ee_rpy=np.array([-1.8, 0, 0]), objects={"cup": pour})
    steps = 0
    while not p.success:
        p = task.update_progress(layout, p, _world(None, **rolled))
        steps += 1
    assert steps == round(POUR_HOLD_S / 0.05)


def test_pill_progress_requires_open_drawer_and_release_inside():
    task = get_task("pill")
    layout = task.sample_layouts(0, 1)[0]
    p = task.update_progress(layout, Progress(), _world(None, grasped="handle"))
    assert p.phase == 1
    p = task.update_progress(layout, p, _world(None, grasped=None, drawer_opening=0.05))
    assert p.phase == 1
    p = task.update_progress(layout, p, _world(None, grasped=None, drawer_opening=0.13))
    assert p.phase == 2
    p = task.update_progress(layout, p, _world(None, grasped="bottle", drawer_opening=0.13))
    assert p.phase == 3
    outside = {"bottle": layout.obj("bottle")}
    assert not task.update_progress(layout, p, _world(None, objects=outside, drawer_opening=0.13)).success
    inside = {"bottle": task.place_pos(layout)}
    assert task.update_progress(layout, p, _world(None, objects=inside, drawer_opening=0.13)).success


def test_every_task_is_registered_with_consistent_phase_metadata():
    for name in TASKS:
        task = get_task(name)
        layout = task.sample_layouts(0, 1)[0]
        phases = task.phases(layout)
        assert [p.name for p in phases] == list(task.phase_names)
        assert {p.subtask for p in phases} == set(task.subtasks)
