"""Plug-ins: outside planners and controllers by module:Class and entry point, through the agent, the
``episode`` and ``bench`` commands (pool and Ray workers), and bench's exit status on error rows.

The documented examples (docs/examples/cost_planner.py, carrot_controller.py) are the plug-ins; the
real-episode tests run the console script in a temporary folder holding a copy of them, as a user
would (the current directory importable, nothing on PYTHONPATH).
"""

from __future__ import annotations

import csv
import importlib
import json
import math
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from stereopath import bench
from stereopath.cli import main
from stereopath.control.agent import Agent, AgentConfig
from stereopath.control.limits import MotionLimits
from stereopath.control.protocol import ControlCommand, Controller, TrajectoryProgress, as_command
from stereopath.control.registry import available_controllers, make_controller, resolve_controller
from stereopath.control.smoothing import smooth_path
from stereopath.control.unicycle_sim import SimNoise, UnicycleSim
from stereopath.episode_cmd import validate_plugins
from stereopath.planning import GridMap, Planner, PlanProblem, TerrainMaps, inflate_occupancy, make_planner
from stereopath.planning.registry import available_planners, planner_accepts_seed, resolve_planner
from stereopath.plugins import PLANNER_GROUP, PluginError

EXAMPLES = Path(__file__).resolve().parents[1] / "docs" / "examples"
STEREOPATH = str(Path(sys.executable).with_name("stereopath"))
EXACT = SimNoise(odom_scale_std=0.0, odom_speed_noise_mps=0.0, odom_yaw_rate_noise_radps=0.0, slip_rate_hz=0.0,
                 fix_rate_hz=0.0)


def _write(path: Path, text: str) -> None:
    """Write a module where the import system may already have listed the folder."""
    path.write_text(textwrap.dedent(text))
    importlib.invalidate_caches()


@pytest.fixture
def plugin_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A folder with a copy of the examples and a dist-info declaring them as entry points (what
    ``pip install`` of docs/examples/pyproject.toml leaves), on sys.path for this test only."""
    for name in ("cost_planner.py", "carrot_controller.py"):
        shutil.copy(EXAMPLES / name, tmp_path / name)
    info = tmp_path / "stereopath_examples-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: stereopath-examples\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[stereopath.planners]\nmine = cost_planner:CostGridPlanner\n\n"
                                           "[stereopath.controllers]\ncarrot = carrot_controller:CarrotController\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


# --- lookup -----------------------------------------------------------------------------------------
def test_planner_and_controller_lookup_by_name_entry_point_and_module(plugin_dir: Path) -> None:
    import carrot_controller
    import cost_planner

    assert resolve_planner("cost_planner:CostGridPlanner") is cost_planner.CostGridPlanner
    assert resolve_planner("mine") is cost_planner.CostGridPlanner
    assert "mine" in available_planners() and "astar" in available_planners()
    assert resolve_controller("carrot") is carrot_controller.CarrotController
    assert resolve_controller("carrot_controller:CarrotController") is carrot_controller.CarrotController
    assert available_controllers()[:1] == ("pure_pursuit",) and "carrot" in available_controllers()
    planner = make_planner("mine", cost_exponent=0.0)
    assert isinstance(planner, Planner) and planner.name == "cost_planner"
    # seed goes to constructors that take it, whoever wrote them
    _write(plugin_dir / "seeded_mod.py", ("""
        class Seeded:
            name = "seeded"
            def __init__(self, seed: int, spread: float = 1.0):
                self.seed = seed
            def plan(self, problem):
                raise NotImplementedError
        class Forwarding:
            name = "forwarding"
            def __init__(self, **options):
                self.options = options
            def plan(self, problem):
                raise NotImplementedError
        NOT_A_CLASS = 3
    """))
    assert planner_accepts_seed("seeded_mod:Seeded") and planner_accepts_seed("prm")
    assert not planner_accepts_seed("seeded_mod:Forwarding") and not planner_accepts_seed("astar")
    assert not planner_accepts_seed("mine")
    ugv = {"max_speed_mps": 0.8, "max_accel_mps2": 1.0, "max_jerk_mps3": 4.0, "max_yaw_rate_radps": 1.0}
    assert Agent(AgentConfig(planner="seeded_mod:Seeded", seed=7), ugv)._planner_options() == {"seed": 7}
    assert Agent(AgentConfig(planner="seeded_mod:Seeded", seed=7, planner_options=(("seed", 3),)),
                 ugv)._planner_options() == {"seed": 3}
    assert Agent(AgentConfig(planner="mine", seed=7), ugv)._planner_options() == {}
    validate_plugins("bench", ["astar", "mine", "cost_planner:CostGridPlanner"], "carrot")  # no SystemExit


@pytest.mark.parametrize(("spec", "message"), [
    ("dijkstra", "unknown planner 'dijkstra'"),
    ("no_such_module_xyz:Planner", "failed to import"),
    ("cost_planner:NoSuchClass", "has no attribute 'NoSuchClass'"),
    ("cost_planner:", "module:Attribute"),
    ("seeded_mod:NOT_A_CLASS", "not a class or factory"),
])
def test_bad_planner_specs_name_the_spec(plugin_dir: Path, spec: str, message: str) -> None:
    _write(plugin_dir / "seeded_mod.py", "NOT_A_CLASS = 3\n")
    with pytest.raises(PluginError, match=message) as err:
        resolve_planner(spec)
    assert spec.rstrip(":") in str(err.value) and "\n" not in str(err.value)


def test_object_without_the_protocol_is_refused(plugin_dir: Path) -> None:
    _write(plugin_dir / "half_mod.py", "class NoPlan:\n    name = 'x'\n\n"
                                            "class NoStep:\n    def __init__(self, trajectory, limits):\n"
                                            "        pass\n")
    with pytest.raises(TypeError, match="plan"):
        make_planner("half_mod:NoPlan")
    traj = smooth_path(np.array([[0.0, 0.0], [2.0, 0.0]]), MotionLimits())
    with pytest.raises(TypeError, match="step"):
        make_controller("half_mod:NoStep", traj, MotionLimits())


def test_a_broken_entry_point_is_a_one_line_error(plugin_dir: Path) -> None:
    (plugin_dir / "stereopath_examples-0.1.dist-info" / "entry_points.txt").write_text(
        "[stereopath.planners]\nbroken = no_such_module_xyz:Planner\n")
    with pytest.raises(PluginError, match=f"entry point 'broken'.*{PLANNER_GROUP}.*failed to load"):
        resolve_planner("broken")


# --- the terrain maps and the example planner --------------------------------------------------------
def _rough_band_problem(map_kind: str = "depth-aware") -> PlanProblem:
    """Flat 6 m x 4 m ground with a rough (cost 5) but traversable band across the straight line."""
    h = 0.1
    free = np.zeros((40, 60), bool)
    free[0, :] = free[-1, :] = True  # walls
    cost = np.ones(free.shape, np.float32)
    cost[8:32, 28:32] = 5.0  # the band leaves gaps at rows 1-7 and 32-38
    height = np.zeros(free.shape, np.float32)
    terrain = TerrainMaps(height_m=height, slope_deg=np.zeros_like(height),
                          cost=np.where(free, np.inf, cost).astype(np.float32), cell_size_m=h, origin_m=(0.0, 0.0))
    grid = GridMap(free, h, (0.0, 0.0))
    return PlanProblem(grid, grid, (0.5, 2.0), (5.5, 2.0), 0.15, map_kind=map_kind, terrain=terrain)


def _path_cost(problem: PlanProblem, wp: np.ndarray) -> float:
    t = problem.terrain
    pts = np.concatenate([np.linspace(a, b, max(2, int(np.linalg.norm(b - a) / 0.01)))[:-1]
                          for a, b in zip(wp[:-1], wp[1:], strict=True)])
    rc = np.floor(np.c_[pts[:, 1], pts[:, 0]] / t.cell_size_m + 0.5).astype(int)
    return float(np.sum(t.cost[rc[:, 0], rc[:, 1]]) * 0.01)


def test_cost_planner_trades_length_for_cheap_ground(plugin_dir: Path) -> None:
    problem = _rough_band_problem()
    shortest = make_planner("cost_planner:CostGridPlanner", cost_exponent=0.0).plan(problem)
    by_cost = make_planner("cost_planner:CostGridPlanner", shortcut_tolerance=0.0).plan(problem)
    default = make_planner("cost_planner:CostGridPlanner").plan(problem)  # legs up to 10 % dearer
    assert shortest.success and by_cost.success and default.success
    blocked = inflate_occupancy(problem.stereo_map.occupied, 0.15, 0.1, outside_occupied=True)
    for result in (shortest, by_cost, default):
        np.testing.assert_allclose(result.waypoints_m[[0, -1]], [[0.5, 2.0], [5.5, 2.0]])
        pts = np.concatenate([np.linspace(a, b, 50) for a, b in zip(result.waypoints_m[:-1],
                                                                     result.waypoints_m[1:], strict=True)])
        rc = np.floor(np.c_[pts[:, 1], pts[:, 0]] / 0.1 + 0.5).astype(int)
        assert not blocked[rc[:, 0], rc[:, 1]].any()  # the footprint keeps clear of the walls
    assert shortest.cost_m == pytest.approx(5.0, abs=0.05)  # straight through the band
    assert by_cost.cost_m > shortest.cost_m + 0.5  # around it, longer ...
    exact = _path_cost(problem, by_cost.waypoints_m)
    assert exact < _path_cost(problem, shortest.waypoints_m) - 0.5  # ... cheaper
    assert exact <= _path_cost(problem, default.waypoints_m) <= 1.1 * exact + 0.05
    # the depth-blind map has no terrain to weigh: the straight line again
    blind = make_planner("cost_planner:CostGridPlanner").plan(_rough_band_problem("depth-blind"))
    assert blind.cost_m == pytest.approx(shortest.cost_m, abs=1e-6)
    walled = PlanProblem(GridMap(np.ones((40, 60), bool), 0.1), None, (0.5, 2.0), (5.5, 2.0), 0.15)
    assert make_planner("mine").plan(walled).reason.startswith("start_in_obstacle")


def test_terrain_maps_from_a_perception_result_and_validation() -> None:
    rows, cols = 4, 5
    obstacles = np.zeros((rows, cols), bool)
    obstacles[1, 1] = True
    score = np.full((rows, cols), 1.0, np.float32)
    score[2, 3] = 0.5
    score[0, 4] = np.nan  # unknown
    trav = SimpleNamespace(relative_height_m=np.full((rows, cols), 0.01, np.float32),
                           slope_deg=np.full((rows, cols), 2.0, np.float32), score=score)
    scene = SimpleNamespace(grid=SimpleNamespace(cell_size_m=0.0625, origin_m=(-1.0, -2.0)), obstacles=obstacles,
                            traversability=trav, height_m=np.zeros((rows, cols), np.float32))
    t = TerrainMaps.from_scene(scene)
    assert t.shape == (rows, cols) and t.cell_size_m == 0.0625 and t.origin_m == (-1.0, -2.0)
    assert math.isinf(t.cost[1, 1]) and t.cost[0, 0] == 1.0 and t.cost[2, 3] == pytest.approx(3.0)
    assert t.cost[0, 4] == pytest.approx(5.0)
    assert not t.cost.flags.writeable and not t.height_m.flags.writeable
    with pytest.raises(ValueError, match="cost must be >= 1"):
        TerrainMaps(t.height_m, t.slope_deg, np.zeros((rows, cols), np.float32), 0.1)
    with pytest.raises(ValueError, match="slope_deg must have the shape"):
        TerrainMaps(t.height_m, np.zeros((2, 2), np.float32), t.cost, 0.1)
    with pytest.raises(ValueError, match="cell_size_m"):
        TerrainMaps(t.height_m, t.slope_deg, t.cost, 0.0)
    with pytest.raises(ValueError, match="terrain must be a TerrainMaps"):
        PlanProblem(None, None, (0, 0), (1, 1), 0.1, terrain=np.zeros((2, 2)))


# --- the controller protocol and the example controller -----------------------------------------------
def test_controller_outputs_and_progress() -> None:
    assert as_command((0.3, -0.1, False)) == (ControlCommand(0.3, -0.1, False), None)
    obj = SimpleNamespace(v_mps=0.2, omega_radps=0.0, done=True, remaining_m=1.5)
    assert as_command(obj) == (ControlCommand(0.2, 0.0, True), 1.5)
    for bad in (0.3, (0.3, 0.1), (math.nan, 0.0, False), ("fast", 0.0, False)):
        with pytest.raises(ValueError, match="mine.step"):
            as_command(bad, "mine")
    loop = np.array([[x, 0.0] for x in np.linspace(0, 2, 201)] + [[2.0, y] for y in np.linspace(0.01, 1, 100)])
    prog = TrajectoryProgress(loop)
    assert prog.remaining_m((0.0, 0.0)) == pytest.approx(3.0, abs=0.02)
    assert prog.remaining_m((1.0, 0.05)) == pytest.approx(2.0, abs=0.02)
    assert prog.remaining_m((0.0, 0.0)) == pytest.approx(2.0, abs=0.02)  # never moves back


@pytest.mark.parametrize("spec", ["pure_pursuit", "carrot"])
def test_controllers_drive_a_smoothed_path_to_its_end(plugin_dir: Path, spec: str) -> None:
    lim = MotionLimits()
    traj = smooth_path(np.array([[0.0, 0.0], [2.5, 0.0], [2.5, 2.5]]), lim)
    ctl = make_controller(spec, traj, lim)
    assert isinstance(ctl, Controller)
    sim = UnicycleSim(0.0, 0.0, 0.0, rng=np.random.default_rng(0), noise=EXACT, dt_s=0.05)
    done, worst, pos = False, 0.0, []
    for _ in range(1200):
        cmd, _ = as_command(ctl.step(tuple(sim.pose), 0.05), spec)
        assert abs(cmd.v_mps) <= lim.max_speed_mps + 1e-9 and abs(cmd.omega_radps) <= lim.max_yaw_rate_radps + 1e-9
        sim.step(cmd.v_mps, cmd.omega_radps)
        pos.append(np.array(sim.pose[:2]))
        done = done or cmd.done
        if done and cmd.v_mps == 0.0:
            break
    assert done
    assert np.linalg.norm(pos[-1] - [2.5, 2.5]) < 0.1
    d = np.min(np.linalg.norm(np.asarray(pos)[:, None, :] - traj.pos_m[None], axis=2), axis=1)
    worst = float(d.max())
    assert worst < 0.25  # it follows the path, not a shortcut to the goal


# --- the command line: validation and exit status ----------------------------------------------------------
def test_cli_refuses_bad_specs_in_one_line_before_any_episode(plugin_dir: Path, tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch,
                                                              capsys: pytest.CaptureFixture) -> None:
    monkeypatch.chdir(plugin_dir)
    _write(plugin_dir / "broken_fn.py", "import no_such_module_xyz\n\ndef run(*a, **k):\n    pass\n")
    cases = [
        (["bench", "--planners", "astar,nope_mod_xyz:P"], "--planners", "nope_mod_xyz:P"),
        (["bench", "--planners", "astar", "--controller", "nope"], "--controller", "'nope'"),
        (["bench", "--episode-fn", "broken_fn:run"], "--episode-fn", "broken_fn:run"),
        (["episode", "--seed", "0", "--planner", "cost_planner:Nope"], "--planner", "cost_planner:Nope"),
        (["episode", "--seed", "0", "--controller", "carrot_controller:Nope"], "--controller", "Nope"),
    ]
    for args, option, value in cases:
        out = tmp_path / "x"
        try:  # a user error is status 2, returned by main() or raised by argparse
            code = main([*args, "--out", str(out)])
        except SystemExit as exc:
            code = exc.code
        err = capsys.readouterr().err
        assert code == 2, args
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1 and option in lines[0] and value in lines[0], err
        assert not (out / bench.CSV_NAME).exists()


def test_bench_exit_status_tells_the_truth(plugin_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                           capsys: pytest.CaptureFixture) -> None:
    monkeypatch.chdir(plugin_dir)
    _write(plugin_dir / "flaky_fn.py", ("""
        import os
        from test_bench import fake_episode

        def run(seed, planner, map_kind, difficulty, env_kwargs=None, **kw):
            if planner == "astar" and os.environ.get("FLAKY_BROKEN") == "1":
                raise RuntimeError("astar is broken today")
            return fake_episode(seed, planner, map_kind, difficulty, env_kwargs)
    """))
    out = tmp_path / "sweep"
    cmd = ["bench", "--episode-fn", "flaky_fn:run", "--planners", "astar,image_based", "--maps", "stereo",
           "--seeds", "0-2", "--workers", "0", "--quiet", "--figure-seeds", "0", "--out", str(out)]
    monkeypatch.setenv("FLAKY_BROKEN", "1")
    assert main(cmd) == 1
    assert "3 episode(s)" in capsys.readouterr().err
    top = (out / "summary.md").read_text().splitlines()[:4]
    assert any("3 of 6 episodes ended in an error" in ln for ln in top), top
    assert main([*cmd, "--keep-errors"]) == 1  # kept: nothing reruns, still untrue
    assert bench.count_errors(out / bench.CSV_NAME) == 3
    monkeypatch.setenv("FLAKY_BROKEN", "0")  # the fix; a plain rerun retries the error rows
    assert main(cmd) == 0
    assert "skipped 3 already done" in capsys.readouterr().err
    rows = bench.read_rows(out / bench.CSV_NAME)
    assert len(rows) == 6 and not any(r["error"] for r in rows)
    assert {r["controller"] for r in rows} == {"pure_pursuit"}
    assert "ended in an error" not in (out / "summary.md").read_text()
    # one controller per output directory
    with pytest.raises(SystemExit) as exc:
        main([*cmd, "--controller", "carrot"])
    assert exc.value.code == 2 and "use another --out" in capsys.readouterr().err


def test_a_csv_from_before_controllers_resumes(tmp_path: Path) -> None:
    from test_bench import fake_episode

    jobs = bench.make_jobs(["astar"], ["stereo"], [0, 1, 2], ["default"])
    bench.run_sweep(jobs[:2], tmp_path, episode_fn=fake_episode, workers=0)
    csv_path = tmp_path / bench.CSV_NAME
    rows = bench.read_rows(csv_path)
    old_fields = [f for f in bench.csv_fields() if f != "controller"]
    with open(csv_path, "w", newline="") as fh:  # the columns of the previous version
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(old_fields)
        writer.writerows([r[f] for f in old_fields] for r in rows)
    again = bench.run_sweep(jobs, tmp_path, episode_fn=fake_episode, workers=0)
    assert (again.skipped, again.ran) == (2, 1)
    after = bench.read_rows(csv_path)
    assert [r["controller"] for r in after] == ["pure_pursuit"] * 3
    assert [{k: v for k, v in r.items() if k != "controller"} for r in after[:2]] == \
        [{k: v for k, v in r.items() if k != "controller"} for r in rows]


# --- Ray workers import plug-ins from the current directory -----------------------------------------------
def test_ray_workers_import_plugins_from_the_current_directory(plugin_dir: Path, tmp_path: Path) -> None:
    pytest.importorskip("ray", reason="ray is not installed (pip install 'stereopath[ray]')")
    _write(plugin_dir / "plan_only.py", ("""
        import sys
        import numpy as np
        from stereopath.planning import GridMap, PlanProblem, make_planner

        def run(seed, planner, map_kind, difficulty, env_kwargs=None, controller="pure_pursuit", **kw):
            grid = GridMap(np.zeros((30, 30), bool), 0.1)
            result = make_planner(planner).plan(PlanProblem(grid, grid, (0.3, 0.3), (2.6, 0.3 + 0.1 * seed), 0.1))
            metrics = {"seed": seed, "planner": planner, "map": map_kind, "difficulty": difficulty,
                       "success": result.success, "reason": result.reason, "path_length_m": result.cost_m,
                       "controller": controller}
            return metrics, None
    """))
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = tmp_path / "ray"
    done = subprocess.run([STEREOPATH, "bench", "--backend", "ray", "--workers", "2", "--episode-fn", "plan_only:run",
                           "--planners", "cost_planner:CostGridPlanner,astar", "--maps", "stereo", "--seeds", "0-1",
                           "--controller", "carrot_controller:CarrotController", "--quiet", "--figure-seeds", "0",
                           "--out", str(out)], cwd=plugin_dir, env=env, capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr[-3000:]
    rows = bench.read_rows(out / bench.CSV_NAME)
    assert len(rows) == 4 and all(r["success"] == "True" and not r["error"] for r in rows), rows
    assert {r["controller"] for r in rows} == {"carrot_controller:CarrotController"}
    lengths = {(r["planner"], r["seed"]): float(r["path_length_m"]) for r in rows}
    assert lengths[("cost_planner:CostGridPlanner", "0")] == pytest.approx(2.3, abs=1e-6)


# --- real episodes: the examples through `stereopath episode` and `stereopath bench` -----------------------
def test_examples_run_through_episode_and_bench(plugin_dir: Path, tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    ep = subprocess.run([STEREOPATH, "episode", "--seed", "0", "--planner", "mine", "--controller",
                         "carrot_controller:CarrotController", "--out", str(tmp_path / "ep")],
                        cwd=plugin_dir, env=env, capture_output=True, text=True, timeout=300)
    assert ep.returncode == 0, ep.stderr[-3000:]
    metrics = json.loads((tmp_path / "ep" / "metrics.json").read_text())
    assert metrics["planner"] == "mine" and metrics["controller"] == "carrot_controller:CarrotController"
    assert metrics["success"] is True and metrics["planning_s"] > 0
    assert metrics["path_length_m"] < 1.5 * metrics["optimal_length_m"]
    out = tmp_path / "bench"
    b = subprocess.run([STEREOPATH, "bench", "--planners", "astar,cost_planner:CostGridPlanner", "--maps", "stereo",
                        "--seeds", "0", "--workers", "2", "--controller", "carrot", "--quiet", "--out", str(out)],
                       cwd=plugin_dir, env=env, capture_output=True, text=True, timeout=300)
    assert b.returncode == 0, b.stderr[-3000:]
    rows = {r["planner"]: r for r in bench.read_rows(out / bench.CSV_NAME)}
    assert set(rows) == {"astar", "cost_planner:CostGridPlanner"}
    for r in rows.values():
        assert r["error"] == "" and r["controller"] == "carrot" and r["success"] == "True", r
    assert "cost_planner:CostGridPlanner" in (out / "summary.md").read_text()
    assert list((out / "paths").rglob("*cost_planner-CostGridPlanner*ctl-carrot.npz"))
    assert list(out.glob("paths_default_*seed0.png"))  # the path figure found this controller's paths
