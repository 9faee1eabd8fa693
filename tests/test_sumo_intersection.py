"""``sumo-intersection``: any SUMO network a user brings, on real SUMO.

The networks are made here by the wheel's ``netgenerate`` / ``netconvert``
(grid with attached roads, random, spider) plus hand-written plain XML for the
broken cases, and the project's own Traffic Junction layouts go through the
same path.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from imanet_sumo.sumo_sim import sumo_home
from networks.intersection import NetworkError, read_network

pytestmark = [pytest.mark.sumo, pytest.mark.timeout(600)]

ENV = "sumo-intersection"
FORWARD, BRAKE = 0, 1


def _tool(name: str) -> str:
    return os.path.join(sumo_home(), "bin", name)


def _run(cmd: list[str]) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "SUMO_HOME": sumo_home()})
    assert proc.returncode == 0, proc.stderr


def _plain(folder: Path, name: str, nodes: str, edges: str, *extra: str) -> Path:
    (folder / f"{name}.nod.xml").write_text(f"<nodes>{nodes}</nodes>")
    (folder / f"{name}.edg.xml").write_text(f"<edges>{edges}</edges>")
    out = folder / f"{name}.net.xml"
    _run([_tool("netconvert"), "-n", str(folder / f"{name}.nod.xml"), "-e", str(folder / f"{name}.edg.xml"),
          "--no-turnarounds", "true", "-o", str(out), *extra])
    return out


@pytest.fixture(scope="module")
def nets(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("nets")
    gen = [_tool("netgenerate"), "-L", "1", "--no-turnarounds", "true"]
    out = {}
    out["grid"] = d / "grid.net.xml"
    _run([*gen, "--grid", "--grid.number", "2", "--grid.length", "60", "--grid.attach-length", "40",
          "-o", str(out["grid"])])
    out["rand"] = d / "rand.net.xml"
    _run([*gen, "--rand", "--rand.iterations", "6", "--rand.max-distance", "110", "--rand.min-distance", "60",
          "--seed", "11", "-o", str(out["rand"])])
    out["spider"] = d / "spider.net.xml"  # a centre node with many links: netgenerate leaves it unregulated
    _run([*gen, "--spider", "--spider.arm-number", "5", "--spider.circle-number", "2", "-j", "priority",
          "-o", str(out["spider"])])
    out["ring"] = d / "ring.net.xml"  # spider without centre: closed rings, no road in from outside
    _run([*gen, "--spider", "--spider.arm-number", "4", "--spider.circle-number", "2", "--spider.omit-center",
          "-j", "priority", "-o", str(out["ring"])])
    out["lights"] = d / "lights.net.xml"
    _run([*gen, "--grid", "--grid.number", "2", "--grid.length", "80", "--grid.attach-length", "60",
          "-j", "traffic_light", "-o", str(out["lights"])])
    out["unregulated"] = d / "unregulated.net.xml"
    _run([*gen, "--grid", "--grid.number", "2", "--grid.length", "60", "--grid.attach-length", "40",
          "-j", "unregulated", "-o", str(out["unregulated"])])
    cross = ('<node id="C" x="0" y="0" type="priority"/>'
             + "".join(f'<node id="a{i}" x="{x}" y="{y}" type="dead_end"/>'
                       for i, (x, y) in enumerate([(60, 0), (0, 60), (-60, 0), (0, -60)])))
    cross_edges = "".join(f'<edge id="in{i}" from="a{i}" to="C" numLanes="1" speed="13.89"/>'
                          f'<edge id="out{i}" from="C" to="a{i}" numLanes="1" speed="13.89"/>' for i in range(4))
    out["cross"] = _plain(d, "cross", cross, cross_edges)
    out["no_internal"] = _plain(d, "no_internal", cross, cross_edges, "--no-internal-links", "true")
    out["one_road"] = _plain(d, "one_road", '<node id="a" x="0" y="0"/><node id="b" x="100" y="0"/>',
                             '<edge id="ab" from="a" to="b" numLanes="1"/>')
    truncated = d / "truncated.net.xml"
    truncated.write_text(out["cross"].read_text()[:900])
    out["truncated"] = truncated
    not_a_net = d / "routes_only.net.xml"
    not_a_net.write_text('<routes><route id="r" edges="a b"/></routes>')
    out["not_a_net"] = not_a_net
    out["empty_net"] = d / "empty.net.xml"
    out["empty_net"].write_text("<net></net>")
    return out


def _routes(folder: Path, name: str, routes: dict[str, str]) -> Path:
    path = folder / f"{name}.rou.xml"
    path.write_text("<routes>" + "".join(f'<route id="{k}" edges="{v}"/>' for k, v in routes.items()) + "</routes>")
    return path


# ------------------------------------------------------------------ reading networks


@pytest.mark.parametrize("name", ["grid", "rand", "cross", "lights"])
def test_netgenerate_networks_give_entries_exits_and_routes(nets, name):
    net = read_network(nets[name])
    assert net.entries and net.exits and net.routes and net.junctions
    for r in net.routes:
        assert r.edges[0] in net.entries and r.edges[-1] in net.exits
        assert r.length > 0 and 0 < r.start <= 5.0
        assert r.lane.rsplit("_", 1)[0] == r.edges[0]
    assert all(j.type not in ("unregulated", "dead_end") for j in net.junctions)
    if name == "cross":  # 4 arms, every entry to each other arm's exit, no U-turns
        assert len(net.routes) == 12 and sorted(net.entries) == ["in0", "in1", "in2", "in3"]
    if name == "lights":
        assert net.signals and "switched off" in net.describe()
        assert "kept and obeyed" in net.describe(keep_signals=True)


def test_route_lengths_are_the_distances_sumo_drives(nets, cores):
    core = cores(ENV, net_file=str(nets["rand"]), p_arrive=0.0)
    core.reset(seed=0)
    phys = core._physics.envs[0]
    for i, r in enumerate(core.network.routes):
        assert phys.enter([0], [i], 0) == []
        vid = phys.veh[0]
        rest = phys.sim._call("test", lambda api: api.vehicle.getDrivingDistance(
            vid, r.edges[-1], core.network.lane_length[r.last_lane]))
        assert r.start + rest == pytest.approx(r.length, abs=0.02)
        phys.sim.remove([vid])
        phys.veh[0] = None
        del phys.slot_of[vid]


def test_unregulated_spider_centre_is_refused_by_name(nets):
    with pytest.raises(NetworkError, match=r"cannot detect collisions at junction\(s\) .*unregulated"):
        read_network(nets["spider"])


def test_closed_network_needs_a_route_file(nets, tmp_path):
    with pytest.raises(NetworkError, match="no entry"):
        read_network(nets["ring"])
    import sumolib

    net = sumolib.net.readNet(str(nets["ring"]))
    edge = net.getEdges()[0]
    nxt = next(iter(edge.getOutgoing()))
    routes = _routes(tmp_path, "ring", {"loop": f"{edge.getID()} {nxt.getID()}"})
    got = read_network(nets["ring"], routes)
    assert [r.name for r in got.routes] == ["loop"] and got.entries == (edge.getID(),)


def _bad_route_files(tmp_path) -> dict[str, tuple[Path, str]]:
    return {
        "missing_edge": (_routes(tmp_path, "missing", {"r": "in0 nowhere"}), "nowhere"),
        "unconnected": (_routes(tmp_path, "unconnected", {"r": "in0 in1"}), "not connected"),
        "no_route": (_routes(tmp_path, "empty", {}), "no <route>"),
    }


@pytest.mark.parametrize("case, pattern", [
    ("truncated", "not well-formed XML"),
    ("not_a_net", "not a SUMO network"),
    ("empty_net", "a <net> without a version or any <edge>"),
    ("one_road", "no junction"),
    ("unregulated", "unregulated"),
    ("no_internal", "no internal lanes"),
    ("absent", "does not exist"),
    ("folder", "is a folder, not a file"),
])
def test_broken_networks_are_clear_errors_and_nothing_is_written(nets, tmp_path, case, pattern):
    from imanet_sumo.train import TrainConfig, train

    net_file = nets.get(case, tmp_path / f"{case}.net.xml")
    if case == "folder":
        net_file.mkdir()
    with pytest.raises(NetworkError, match=pattern):
        read_network(net_file)
    out = tmp_path / "run"
    with pytest.raises(ValueError, match=pattern):
        train(ENV, "nc", out=out, config=TrainConfig(epochs=1, batch_size=60, updates_per_epoch=1),
              overrides={"net_file": str(net_file), "max_steps": 20}, progress=False)
    assert not out.exists()


@pytest.mark.parametrize("case", ["missing_edge", "unconnected", "no_route"])
def test_bad_route_files_are_clear_errors(nets, tmp_path, case):
    path, pattern = _bad_route_files(tmp_path)[case]
    with pytest.raises(NetworkError, match=pattern):
        read_network(nets["cross"], path)


def test_traffic_junction_layout_through_this_path(cores):
    """The generated easy level with its own routes file: SUMO reports the crossing collision at J3_3.

    (Its lanes allow 50 m/s; cars that start at 5 m/s and accelerate at 2.6 m/s^2
    cross the junction at a speed SUMO's 0.25 s steps still catch.)"""
    import networks
    from gridworld.junction_layout import build_layout

    files = networks.network_files("easy")
    core = cores(ENV, net_file=str(files["net"]), route_file=str(files["routes"]), p_arrive=1.0, n_max=2,
                 max_steps=12, depart_speed=5.0)
    assert [r.name for r in core.network.routes] == [r.name for r in build_layout("easy").routes]
    core.reset(seed=0)
    events = []
    for _ in range(12):
        res = core.step(np.zeros((1, 2), dtype=np.int64))
        events += res.infos[0]["collision_events"]
    assert any(e["junction"] == "J3_3" for e in events)
    assert res.infos[0]["metrics"]["success"] == 0.0


# --------------------------------------------------------------------- the env


def _acts(seeds, t, n):
    return np.array([[(s * 7919 + t * 31 + i * 17) % 3 == 0 for i in range(n)] for s in seeds], dtype=np.int64)


def _nan_free(records):
    return [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()} for r in records]


def _play(core, seed):
    obs, _ = core.reset(seed=seed)
    seeds = [seed + b for b in range(core.num_envs)]
    out, rewards, events = [obs.copy()], [], [[] for _ in range(core.num_envs)]
    t = 0
    while True:
        t += 1
        res = core.step(_acts(seeds, t, core.n_agents))
        out.append(res.obs.copy())
        rewards.append(res.rewards.copy())
        for b in range(core.num_envs):
            events[b] += res.infos[b]["collision_events"]
        if res.done.all():
            break
    return (np.stack(out), np.stack(rewards), [i["metrics"] for i in res.infos],
            [_nan_free(i.get("conflicts", [])) for i in res.infos], [_nan_free(e) for e in events])


@pytest.mark.parametrize("batching", ["copies", "workers"])
def test_env_b_of_a_batch_is_the_single_env_seeded_s_plus_b(nets, cores, batching):
    kw = dict(net_file=str(nets["rand"]), p_arrive=0.3, max_steps=30, ssm=True)
    core = cores(ENV, 3, batching=batching, **kw)
    batch = _play(core, 5)
    core.close()  # libsumo: one live simulation per process
    assert sum(m["collisions"] for m in batch[2]) > 0  # the comparison covers collisions
    for b in range(3):
        single = cores(ENV, 1, **kw)
        one = _play(single, 5 + b)
        single.close()
        assert np.array_equal(batch[0][:, b], one[0][:, 0])
        assert np.array_equal(batch[1][:, b], one[1][:, 0])
        assert batch[2][b] == one[2][0]
        assert batch[3][b] == one[3][0]
        assert batch[4][b] == one[4][0]


def test_seeded_episodes_repeat_exactly(nets, cores):
    core = cores(ENV, net_file=str(nets["cross"]), p_arrive=0.2, max_steps=25, ssm=True)
    first, second = _play(core, 3), _play(core, 3)
    assert np.array_equal(first[0], second[0]) and first[2] == second[2]
    unnumbered = lambda records: [{k: v for k, v in r.items() if k != "episode"} for r in records]  # noqa: E731
    assert first[3][0] and unnumbered(first[3][0]) == unnumbered(second[3][0])  # the env's episode count moved on


def test_observation_is_one_size_everywhere_and_sees_the_car_ahead(nets, cores):
    n, k = 4, 3
    dims = set()
    for name in ("rand", "grid"):
        core = cores(ENV, net_file=str(nets[name]), n_max=n, k=k, p_arrive=0.0)
        dims.add(core.obs_dim)
        core.close()
    assert dims == {n + 3 + 6 * k + 2}
    core = cores(ENV, net_file=str(nets["cross"]), route_file=str(_routes(
        nets["cross"].parent, "straight", {"ew": "in0 out2"})), n_max=n, k=k, p_arrive=1.0, max_steps=30)
    obs, alive = core.reset(seed=0)
    assert alive[0].tolist() == [True, False, False, False]
    res = core.step(np.zeros((1, n), dtype=np.int64))  # slot 0 drives on; slot 1 enters behind it
    obs, alive = res.obs[0], res.alive[0]
    assert alive[:2].all()
    behind, ahead = obs[1, n + 3:n + 9], obs[0, n + 3:n + 9]
    assert behind[0] == 1.0 and behind[1] > 0 and abs(behind[2]) < 1e-6 and behind[3] == pytest.approx(1.0)
    assert ahead[0] == 1.0 and ahead[1] < 0
    assert behind[1] == pytest.approx(-ahead[1])
    assert obs[0, n] == pytest.approx(1.0) and 0 < obs[0, n + 2] < 1  # full speed, part of the way
    assert obs[0, -2] == 1.0 and obs[1, -2:].sum() == 0.0  # last action: forward / none yet
    assert not obs[~alive].any()


def test_signals_are_switched_off_unless_kept(nets, cores):
    speeds = {}
    for keep in (False, True):
        core = cores(ENV, net_file=str(nets["lights"]), p_arrive=0.3, max_steps=60, keep_signals=keep)
        core.reset(seed=1)
        while True:
            res = core.step(np.zeros((1, core.n_agents), dtype=np.int64))
            if res.done[0]:
                break
        speeds[keep] = res.infos[0]["metrics"]["mean_speed"]
        core.close()
    assert speeds[True] < speeds[False] - 1.0  # kept lights stop some of the always-forward cars


def test_metrics_and_conflict_records(nets, cores):
    core = cores(ENV, net_file=str(nets["cross"]), p_arrive=0.3, max_steps=40, ssm=True)
    obs, rewards, metrics, conflicts, events = _play(core, 0)
    m = metrics[0]
    for key in ("success", "collisions", "cars_completed", "mean_speed", "travel_time", "hard_brakes",
                "throughput", "conflicts", "insert_failures"):
        assert key in m
    assert m["throughput"] == pytest.approx(m["cars_completed"] * 3600 / 40)
    assert m["conflicts"] == len(conflicts[0]) and m["collisions"] == len(events[0])
    for c in conflicts[0]:
        assert c["junction"] in ("", "C") and c["route_a"] in {r.name for r in core.network.routes}


# ------------------------------------------------------------- downstream tools


def test_train_evaluate_transfer_export_report(nets, tmp_path):
    from analysis.collisions import export_collisions
    from analysis.report import build_report
    from imanet_sumo.evaluate import evaluate
    from imanet_sumo.train import TrainConfig, train

    kw = {"n_max": 6, "max_steps": 30, "p_arrive": 0.3}
    run = train(ENV, "imanet", out=tmp_path / "run", config=TrainConfig(epochs=1, batch_size=60, updates_per_epoch=2),
                overrides={"net_file": os.path.relpath(nets["cross"]), **kw}, progress=False)
    config = json.loads((run / "config.json").read_text())
    assert config["overrides"]["net_file"] == str(nets["cross"].resolve())  # absolute, wherever it is read
    own = evaluate(run, episodes=6, num_envs=3)
    assert own["overrides"]["ssm"] is True
    assert (run / "eval" / ENV / "conflicts.csv").is_file() and (run / "eval" / ENV / "attention.npz").is_file()
    other = evaluate(run, env_id=ENV, episodes=6, num_envs=3, overrides={"net_file": str(nets["rand"]), **kw})
    assert other["folder"] == f"{ENV}@rand" and (run / "eval" / f"{ENV}@rand" / "episodes.csv").is_file()
    raw = (run / "eval" / ENV / "collisions.csv").read_text()
    with pytest.raises(ValueError, match="the run's own evaluations: export-collisions writes elsewhere"):
        export_collisions(run, run / "eval" / ENV / "collisions.csv")
    assert (run / "eval" / ENV / "collisions.csv").read_text() == raw
    written = export_collisions(run, tmp_path / "events.csv")
    assert written and all(p.is_file() for p in written)
    # Its config.json names the run too, stats and all; a folder of several runs is refused.
    export_collisions(run, tmp_path / "again.csv", stats_dir=tmp_path / "stats")
    by_config = export_collisions(run / "config.json", tmp_path / "again.csv", stats_dir=tmp_path / "stats-c")
    per_step = tmp_path / "stats-c" / ENV / "collisions_per_step.csv"
    assert per_step in by_config
    assert per_step.read_text() == (tmp_path / "stats" / ENV / "collisions_per_step.csv").read_text()
    for name in ("a", "b"):
        shutil.copytree(run, tmp_path / "two" / name)
    with pytest.raises(ValueError, match="holds 2 runs; export-collisions takes one run folder"):
        export_collisions(tmp_path / "two", tmp_path / "none.csv")
    assert not (tmp_path / "none.csv").exists()
    from analysis.collisions import load_conflicts

    conflicts = load_conflicts([run])
    by_eval = conflicts.groupby("eval_env")["eval_net_file"].first().to_dict()
    assert by_eval[f"{ENV}@rand"] == str(nets["rand"]) and by_eval[ENV] == str(nets["cross"].resolve())
    # The run's own task goes with it to the other network: only the network needs naming.
    alone = evaluate(run, episodes=6, num_envs=3, overrides={"net_file": str(nets["rand"])})
    assert alone["folder"] == f"{ENV}@rand" and alone["metrics"] == other["metrics"]
    # Another task on that network, and another file of the same name, go beside it, never over it.
    busier = evaluate(run, episodes=6, num_envs=3, overrides={"net_file": str(nets["rand"]), "p_arrive": 0.5})
    assert busier["folder"] == f"{ENV}@rand+p_arrive=0.5"
    assert json.loads((run / "eval" / f"{ENV}@rand" / "summary.json").read_text())["overrides"]["p_arrive"] == 0.3
    namesake = tmp_path / "elsewhere" / "rand.net.xml"
    namesake.parent.mkdir()
    shutil.copy(nets["grid"], namesake)
    apart = evaluate(run, episodes=6, num_envs=3, overrides={"net_file": str(namesake)})
    assert apart["folder"].startswith(f"{ENV}@rand-") and apart["folder"] != f"{ENV}@rand"
    copy = tmp_path / "copy" / "rand.net.xml"  # the same network's bytes elsewhere: the same folder
    copy.parent.mkdir()
    shutil.copy(nets["rand"], copy)
    assert evaluate(run, episodes=6, num_envs=3, overrides={"net_file": str(copy)})["folder"] == f"{ENV}@rand"
    with pytest.raises(ValueError, match=r"n_max \+ 3 \+ 6 k \+ 2, so give the run's --set n_max=6 --set k=4"):
        evaluate(run, env_id=ENV, episodes=2, overrides={"net_file": str(nets["rand"]), "n_max": 5})
    index = build_report([run], tmp_path / "report")
    text = index.read_text()
    assert f"on {ENV}@rand" in text and f"on {ENV}" in text


def test_junction_names_that_look_like_numbers_stay_names(tmp_path):
    from analysis.collisions import read_conflicts, read_events

    (tmp_path / "c.csv").write_text("episode,env_episode,step,end_step,begin,end,car_a,car_b,route_a,route_b,"
                                    "junction,kind,min_ttc,pet,max_drac,x,y\n0,1,2,3,1.0,2.0,0,1,1>2,3>4,1,crossing,"
                                    "nan,0.5,nan,1.0,2.0\n")
    assert read_conflicts(tmp_path / "c.csv")["junction"].tolist() == ["1"]
    (tmp_path / "e.csv").write_text("episode,step,sumo_time,junction,lane,x,y,car_a,car_b,route_a,route_b,speed_a,"
                                    "speed_b,type\n0,3,2.5,2,:2_0_0,1.0,2.0,0,1,a,b,5.0,6.0,junction\n")
    assert read_events(tmp_path / "e.csv")["junction"].tolist() == ["2"]


def test_cli_inspect(nets, capsys):
    from imanet_sumo.cli import main

    assert main(["networks", "inspect", str(nets["cross"])]) == 0
    out = capsys.readouterr().out
    assert "entries (4): in0, in1, in2, in3" in out and "routes (12)" in out and "signals: none" in out
    assert main(["networks", "inspect", str(nets["spider"])]) == 2
    assert "unregulated" in capsys.readouterr().err


def test_sweep_tags_a_network_by_its_file_name():
    from imanet_sumo.runs import override_tag

    a = override_tag({"net_file": "a/star5.net.xml"})
    b = override_tag({"net_file": "b/star5.net.xml"})
    assert a.startswith("+net_file=star5+") and a != b


def test_sweep_recognises_its_runs_on_a_network_given_by_relative_path(nets, tmp_path, monkeypatch):
    """The trainer saves the network as an absolute path; the sweep's check of a run folder
    (before resuming or skipping it) must accept that as the sweep file's relative path."""
    from imanet_sumo.sweep import check_run_folder
    from imanet_sumo.sweep_file import load_sweep

    monkeypatch.chdir(nets["cross"].parent)
    sweep_file = tmp_path / "s.toml"
    sweep_file.write_text('out = "runs"\nagents = ["nc"]\nenvs = ["sumo-intersection"]\nseeds = [0]\n'
                          '[overrides]\nnet_file = "cross.net.xml"\n[train]\nepochs = 1\n')
    sweep = load_sweep(sweep_file)
    (run,) = sweep.runs()
    folder = tmp_path / "run"
    folder.mkdir()
    config = {"env_id": ENV, "agent": "nc", "seed": 0, "overrides": {"net_file": str(nets["cross"])}}
    (folder / "config.json").write_text(json.dumps(config))
    check_run_folder(folder, run)
    config["overrides"]["net_file"] = str(nets["rand"])
    (folder / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match="holds another run"):
        check_run_folder(folder, run)


def test_compare_refuses_a_run_of_a_users_network(nets, tmp_path):
    from imanet_sumo.compare import compare
    from imanet_sumo.train import TrainConfig, train

    run = train(ENV, "nc", out=tmp_path / "run", config=TrainConfig(epochs=1, batch_size=30, updates_per_epoch=1),
                overrides={"net_file": str(nets["cross"]), "max_steps": 30}, progress=False)
    with pytest.raises(ValueError, match="not a grid layout.*imanet-sumo evaluate RUN --env sumo-intersection"):
        compare([run], level="easy", episodes=2)
