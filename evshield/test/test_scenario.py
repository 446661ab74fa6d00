"""Scenario validation: defaults, bad-input table, per-node parameters."""

from pathlib import Path

import pytest
import yaml

from evshield import scenario as scn
from evshield.session import expected_graph, node_parameters, write_params_file

REPO = Path(__file__).resolve().parents[2]


def test_defaults_are_the_paper_attack_1():
    sc = scn.from_dict({})
    assert sc["attack.type"] == "static" and sc["attack.magnitude_mw"] == 800.0
    assert sc.attack_buses == [3, 4, 24, 29] and sc["attack.start_s"] == 5.0
    assert sc.fleet_mw == 2064.0 and sum(sc.ev_capacity_mw()) == pytest.approx(2064.0)
    assert sc["duration_s"] == 30.0 and sc.window_start_s == 5.0


def test_default_scenario_file_is_valid():
    sc = scn.load(REPO / "scenarios" / "default.yaml", check_files=False)
    assert sc.name == "default" and sc["compare_no_mitigation"] is True
    assert sc.resolve("controller.gain_file").name == "mixed_robust"


def test_static_exciter_scenario_uses_its_case_and_gain(tmp_path):
    """The issue-13 case with its own gain; the observer's check refuses the base case's gain."""
    from offline_synthesis.errors import GainFileError
    from offline_synthesis.gainfile import load_gain_file

    sc = scn.load(REPO / "scenarios" / "static_exciters_attack1.yaml")
    assert sc["plant.type"] == "andes" and sc["attack.type"] == "static"
    assert sc.resolve("plant.case").name == "ieee39_static_exciters.xlsx"
    p = node_parameters(sc, tmp_path / "bag")
    assert p["grid_sim"]["case_path"].endswith("ieee39_static_exciters.xlsx")
    expected = p["observer"]["expected_case_hash"]
    assert expected == p["defender"]["expected_case_hash"]
    assert load_gain_file(sc.resolve("controller.gain_file"), expected).case_hash == expected
    base_gain = sc.resolve("controller.gain_file").parent / "mixed_robust"
    with pytest.raises(GainFileError, match="made for case") as err:
        load_gain_file(base_gain, expected)
    assert "\n" not in str(err.value)


BAD = [
    ({"duration_s": "long"}, r"duration_s: expected a number, got 'long'"),
    ({"duration_s": 0}, r"duration_s: must be > 0"),
    ({"ros": {"domain_id": 300}}, r"ros.domain_id: must be in 0..101, got 300"),
    ({"ros": {"domain_id": 4.5}}, r"ros.domain_id: expected an integer"),
    ({"ros": {"mode": "lock-step"}}, r"ros.mode: expected one of lockstep, realtime.*did you mean 'lockstep'"),
    ({"ros": {"plant_cpu": "first"}}, r"ros.plant_cpu: expected 'last', 'none' or a CPU number, got 'first'"),
    ({"ros": {"plant_cpu": -1}}, r"ros.plant_cpu: expected 'last', 'none' or a CPU number, got -1"),
    ({"plant": {"type": "andes2"}}, r"plant.type: expected one of linear, andes"),
    ({"attack": {"buses": [3, 5]}}, r"attack.buses: bus 5 is not a load bus"),
    ({"attack": {"buses": [3, 3]}}, r"attack.buses: a bus is listed twice"),
    ({"attack": {"buses": []}}, r"attack.buses: expected a non-empty list"),
    ({"attack": {"start_s": 40}}, r"attack.start_s \(40\) is not before duration_s"),
    ({"attack": {"stop_s": 1}}, r"attack.stop_s is not after attack.start_s"),
    ({"atack": {}}, r"unknown key 'atack' \(did you mean 'attack'\?\)"),
    ({"attack": {"magnitude": 5}}, r"unknown key 'attack.magnitude' \(did you mean 'attack.magnitude_mw'\?\)"),
    ({"attack": 5}, r"attack: expected a mapping"),
    ({"delays": {"std_ms": 2}}, r"delays.std_ms is set but the delay is fixed"),
    ({"delays": {"type": "gaussian", "mean_ms": 5, "max_ms": 2}}, r"max_ms is below"),
    ({"compare_no_mitigation": "yes"}, r"compare_no_mitigation: expected true or false"),
    ({"controller": {"open_loop": True}}, r"open_loop runs no control room, but controller.enabled"),
    ({"controller": {"enabled": False, "open_loop": True}, "faults": {"nan_frame_s": 1.0}},
     r"open_loop runs no control room, but faults.inject is set"),
    ({"controller": {"enabled": False, "open_loop": True}, "ocpp": {"transport": "websocket"}},
     r"open_loop runs no control room, but ocpp.transport is websocket"),
    ({"name": "a b"}, r"name: 'a b' is not allowed"),
    ({"faults": {"inject": [{"kind": "kill", "node": "nobody", "at_s": 1}]}},
     r"faults.inject\[0\].node: 'nobody' is not one of"),
    ({"faults": {"inject": [{"kind": "kill", "node": "observer", "at_s": 99}]}},
     r"faults.inject\[0\] \(kill\): starts at 99 s, not before duration_s"),
    ({"faults": {"inject": [{"kind": "loss", "percent": 101}]}}, r"percent: 101 is outside"),
    ({"faults": {"inject": [{"kind": "loss"}]}}, r"faults.inject\[0\].percent: required"),
    ({"faults": {"inject": [{"kind": "teleport"}]}}, r"unknown kind 'teleport'"),
    ({"faults": {"inject": [{"kind": "loss", "percent": 5, "colour": 1}]}}, r"unknown key\(s\) colour"),
    ({"faults": {"inject": [{"kind": "stall", "at_s": 1, "duration_s": 2}]}}, r"needs ros.mode realtime"),
    ({"faults": {"inject": {"kind": "loss"}}}, r"expected a list of faults"),
    ({"nodes": {"defender": {"x": {"y": 1}}}}, r"nodes.defender.x: a ROS parameter must be"),
    ([1, 2], r"expected a mapping at the top level"),
]


@pytest.mark.parametrize("data,message", BAD, ids=[m.split(":")[0][:30] for _, m in BAD])
def test_bad_input_is_one_clear_line(data, message):
    with pytest.raises(scn.ScenarioError, match=message) as info:
        scn.from_dict(data)
    assert "\n" not in str(info.value)


def test_file_errors(tmp_path):
    with pytest.raises(scn.ScenarioError, match="does not exist"):
        scn.load(tmp_path / "nope.yaml")
    p = tmp_path / "bad.yaml"
    p.write_text("attack: [1, 2\n")
    with pytest.raises(scn.ScenarioError, match=r"not valid YAML at line \d+"):
        scn.load(p)
    p.write_text("plant: {type: linear, model: missing.npz}\n")
    with pytest.raises(scn.ScenarioError, match=r"plant.model: .*missing.npz does not exist"):
        scn.load(p)
    p.write_text(f"plant: {{model: {REPO}/offline_synthesis/offline_synthesis/case/ieee39_linear.npz}}\n"
                 "controller: {gain_file: nothing_here}\n")
    with pytest.raises(scn.ScenarioError, match=r"controller.gain_file: .*nothing_here does not exist"):
        scn.load(p)


def test_paths_relative_to_the_scenario_and_package_urls(tmp_path):
    (tmp_path / "m.npz").write_bytes(b"")
    sc = scn.from_dict({"plant": {"model": "m.npz"}}, tmp_path / "s.yaml", tmp_path)
    assert sc.resolve("plant.model") == tmp_path / "m.npz"
    sc = scn.from_dict({})
    assert sc.linear_model_path.parts[-3:] == ("offline_synthesis", "case", "ieee39_linear.npz")
    with pytest.raises(scn.ScenarioError, match="not importable"):
        scn.from_dict({"plant": {"model": "package://no_such_pkg/x"}}).resolve("plant.model")


def test_with_values_validates():
    sc = scn.from_dict({})
    assert sc.with_values(**{"ros.domain_id": 7})["ros.domain_id"] == 7
    with pytest.raises(scn.ScenarioError, match="domain_id"):
        sc.with_values(**{"ros.domain_id": -1})
    with pytest.raises(scn.ScenarioError, match="unknown scenario key"):
        sc.with_values(**{"nope": 1})


def test_node_parameters(tmp_path):
    sc = scn.from_dict({"duration_s": 12.0, "delays": {"type": "gaussian", "mean_ms": 4, "std_ms": 2},
                        "faults": {"nan_frame_s": 7.0}, "ros": {"mode": "realtime"},
                        "nodes": {"defender": {"threshold_hz": 0.02}}})
    p = node_parameters(sc, tmp_path / "bag")
    assert p["grid_sim"]["end_time_s"] == 12.0 and p["grid_sim"]["realtime"] is True
    assert p["grid_sim"]["inject_nan_seq"] == 700
    assert p["cms_ocpp_bridge"]["delay_mode"] == "gaussian"
    assert p["cms_ocpp_bridge"]["delay_mean_s"] == pytest.approx(0.004)
    assert p["cms_ocpp_bridge"]["delay_max_s"] == pytest.approx(0.010)
    assert p["defender"]["threshold_hz"] == 0.02            # pass-through override
    assert p["attacker"]["total_mw"] == 800.0 and p["attacker"]["stop_s"] == -1.0
    off = node_parameters(sc.with_values(**{"nodes.defender": {}}), tmp_path / "bag",
                          defender_enabled=False)
    assert off["defender"]["threshold_hz"] > 1e6             # never engages
    f = write_params_file(tmp_path / "p" / "grid.yaml", p["grid_sim"])
    assert yaml.safe_load(f.read_text())["/**"]["ros__parameters"]["end_time_s"] == 12.0


def test_a_lockstep_observer_waits_longer_than_the_plant(tmp_path):
    """In lock-step the plant, not the observer's wall clock, ends a frame's wait for its
    command (the plant's resend comes first); realtime keeps the node's short wait."""
    lock = node_parameters(scn.from_dict({}), tmp_path / "bag")
    assert lock["observer"]["input_wait_s"] == 2 * 0.5           # the plant's default deadline
    slow = node_parameters(scn.from_dict({"nodes": {"grid_sim": {"deadline_s": 2.0}}}),
                           tmp_path / "bag")
    assert slow["observer"]["input_wait_s"] == 4.0
    realtime = node_parameters(scn.from_dict({"ros": {"mode": "realtime"}}), tmp_path / "bag")
    assert "input_wait_s" not in realtime["observer"]
    mine = node_parameters(scn.from_dict({"nodes": {"observer": {"input_wait_s": 0.01}}}),
                           tmp_path / "bag")
    assert mine["observer"]["input_wait_s"] == 0.01              # the scenario's own wins


def test_expected_graph_covers_the_data_flow():
    g = expected_graph()
    assert g["/evshield/pmu"] == (1, 5) and g["/evshield/ev_command"] == (1, 3)
    assert all(pub >= 1 and sub >= 1 for pub, sub in g.values())
    assert g["/clock"] == (1, 1)          # the recorder; the launcher follows the run status
    bare = expected_graph(open_loop=True)  # no control room: plant, attacker, recorder
    assert set(g) - set(bare) == {"/evshield/state_estimate", "/evshield/ev_command",
                                  "/evshield/ev_applied"}
    assert bare["/evshield/pmu"] == (1, 2) and bare["/evshield/attack"] == (1, 2)


def test_an_open_loop_run_starts_no_control_room(tmp_path):
    from evshield.session import run_roles
    sc = scn.from_dict({"controller": {"enabled": False, "open_loop": True}})
    assert run_roles(sc) == ("recorder", "grid_sim", "attacker")
    assert len(run_roles(scn.from_dict({"controller": {"enabled": False}}))) == 6
    p = node_parameters(sc, tmp_path / "bag")["grid_sim"]
    assert p["expect_ev"] is False and p["min_subscribers"] == 2 and p.get("expect_attack", True)
    full = node_parameters(scn.from_dict({}), tmp_path / "bag")["grid_sim"]
    assert full["expect_ev"] is True and full["min_subscribers"] == 5


def test_schema_markdown_lists_every_key():
    md = scn.schema_markdown()
    for f in scn.FIELDS:
        assert f"`{f.path}`" in md


def test_a_scenario_on_another_grid_gives_every_node_its_channels(tmp_path):
    from offline_synthesis.case_spec import load_case_spec
    npcc = load_case_spec("npcc")
    sc = scn.from_dict({"plant": {"type": "andes", "case": "npcc"}, "attack": {"magnitude_mw": 2000.0}})
    assert sc.attack_buses == list(npcc.attack_buses) and sc.fleet_mw == npcc.fleet_mw
    assert sc.linear_model_path == npcc.linear_model
    p = node_parameters(sc, tmp_path / "bag")
    for role in ("grid_sim", "observer", "defender", "cms_ocpp_bridge"):
        assert p[role]["ev_buses"] == list(npcc.ev_buses), role
    for role in ("defender", "cms_ocpp_bridge"):
        assert sum(p[role]["ev_capacity_mw"]) == pytest.approx(npcc.fleet_mw)
    assert p["grid_sim"]["attack_buses"] == p["attacker"]["attack_buses"] == list(npcc.attack_buses)
    assert p["recorder"]["case_hash"] == npcc.digest() == p["observer"]["expected_case_hash"]
    with pytest.raises(scn.ScenarioError, match="attack.buses: bus 4 is not a load bus of the npcc"):
        scn.from_dict({"plant": {"case": "npcc"}, "attack": {"buses": [4, 78]}})
    with pytest.raises(scn.ScenarioError, match="plant.case: .*grid case not found"):
        scn.from_dict({"plant": {"case": "nowhere.xlsx"}}, tmp_path / "s.yaml", tmp_path)
