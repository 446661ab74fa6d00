"""A case is data: the New England case file, its checks, and no bus list left in the code."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

from offline_synthesis.case_spec import NEW_ENGLAND, load_case_spec, parse_case_spec, resolve_case
from offline_synthesis.errors import CaseError

REPO = Path(__file__).resolve().parents[2]
CASE_FILE = NEW_ENGLAND.source
#: The case file in the repository (the packaged one may be an installed copy).
REPO_CASE_FILE = REPO / "offline_synthesis" / "offline_synthesis" / "case" / "new_england.yaml"


def test_the_packaged_case_file_matches_its_andes_case():
    import andes

    ss = andes.load(str(NEW_ENGLAND.andes_case), setup=False, no_output=True, default_config=True)
    NEW_ENGLAND.check_against(ss)                 # every listed load is the case's, at its bus
    assert len(NEW_ENGLAND.ev_buses) == 19 and set(NEW_ENGLAND.ev_buses) == set(NEW_ENGLAND.loads_mw)
    assert NEW_ENGLAND.ev_capacity_mw().sum() == pytest.approx(NEW_ENGLAND.fleet_mw)


def test_a_load_the_andes_case_does_not_have_is_refused():
    import andes

    data = yaml.safe_load(CASE_FILE.read_text())
    data["loads_mw"][5] = 10.0                    # bus 5 exists but carries no load
    spec = parse_case_spec(data, CASE_FILE)
    ss = andes.load(str(spec.andes_case), setup=False, no_output=True, default_config=True)
    with pytest.raises(CaseError, match="bus 5 has no load"):
        spec.check_against(ss)


@pytest.mark.parametrize("change, message", [
    (lambda d: d.update(ev_buses=[3, 99]), "ev_buses: bus 99 is not a load bus"),
    (lambda d: d.update(attack_buses=[3, 3]), "listed twice"),
    (lambda d: d.update(attack_buses=[]), "non-empty list"),
    (lambda d: d.update(colour="red"), "unknown key 'colour'"),
    (lambda d: d.pop("loads_mw"), "loads_mw is missing"),
    (lambda d: d.update(ev_buses=[3, 7], loads_mw={**d["loads_mw"], 7: -1.0}),
     "bus 7 has no positive load"),
    (lambda d: d.update(changes=[{"model": "IEEEX1", "idx": "all", "param": "KE"}]),
     r"changes\[0\]: expected keys"),
    (lambda d: d.update(fleet={"total_mw": 10.0, "split": "random"}), "fleet.split"),
    (lambda d: d.update(r_rel=0), "r_rel: expected an effort weight > 0"),
    (lambda d: d.update(r_rel="high"), "r_rel: expected an effort weight > 0"),
], ids=["unknown-ev-bus", "repeated", "empty", "unknown-key", "no-loads", "negative-load",
        "change-without-value", "bad-split", "zero-r-rel", "text-r-rel"])
def test_bad_case_files_are_one_line_errors(change, message):
    data = yaml.safe_load(CASE_FILE.read_text())
    change(data)
    with pytest.raises(CaseError, match=message) as err:
        parse_case_spec(data, CASE_FILE)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("name", ["npcc", "wecc"])
def test_the_bigger_grids_match_their_andes_cases(name):
    spec = load_case_spec(name)
    ss = spec.load_andes()                        # PSS/E raw + dyr, the case fixes applied
    spec.check_against(ss)
    assert not set(spec.ev_buses) & {b for b, mw in spec.loads_mw.items() if mw <= 0}
    assert spec.ev_capacity_mw().sum() == pytest.approx(spec.fleet_mw)
    for change in spec.changes:                   # each fix took effect
        model = ss.models[change.model]
        values = getattr(model, change.param).v
        picked = values if change.idx == "all" else [values[list(model.idx.v).index(change.idx)]]
        assert all(v == change.value for v in picked)


def test_each_grid_names_the_effort_weight_its_gain_verifies_with():
    """NPCC's robust gain at New England's r_rel 0.1 destabilizes the full-order observer loop;
    its case file's 0.5 is what ``evshield synthesize --case npcc`` uses without --r-rel."""
    assert load_case_spec("new_england").r_rel == 0.1
    assert load_case_spec("npcc").r_rel == 0.5
    data = yaml.safe_load(CASE_FILE.read_text())
    data.pop("r_rel", None)
    assert parse_case_spec(data, CASE_FILE).r_rel == 0.1


def _npcc_with(tmp_path, **changes):
    data = yaml.safe_load(load_case_spec("npcc").source.read_text())
    data.update(changes)
    return parse_case_spec(data, tmp_path / "grid.yaml")


def test_a_load_bus_the_andes_case_does_not_have_is_refused(tmp_path):
    spec = _npcc_with(tmp_path, loads_mw={**load_case_spec("npcc").loads_mw, 999: 10.0})
    with pytest.raises(CaseError, match="no bus 999 in npcc.raw"):
        spec.check_against(spec.load_andes())


def test_a_model_andes_does_not_support_is_refused(tmp_path):
    dyr = tmp_path / "bad.dyr"
    dyr.write_text(load_case_spec("npcc").dyr.read_text() + "     21 'FOOBAR' 1  1.0 2.0 /\n")
    spec = _npcc_with(tmp_path, dyr=str(dyr))
    with pytest.raises(CaseError, match="bad.dyr: ANDES does not support model FOOBAR") as err:
        spec.load_andes()
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("change, message", [
    ({"model": "NOSUCH", "idx": "all", "param": "KE", "value": 1}, "ANDES has no model 'NOSUCH'"),
    ({"model": "IEEEX1", "idx": "IEEEX1_99", "param": "KE", "value": 1}, "no device 'IEEEX1_99'"),
    ({"model": "IEEEX1", "idx": "all", "param": "XX", "value": 1}, "no parameter 'XX'"),
], ids=["model", "device", "parameter"])
def test_a_change_to_something_the_case_lacks_is_refused(tmp_path, change, message):
    spec = _npcc_with(tmp_path, changes=[change])
    with pytest.raises(CaseError, match=message):
        spec.load_andes()


def test_resolve_case_takes_names_files_and_bare_andes_cases():
    assert resolve_case(None) is NEW_ENGLAND and resolve_case("") is NEW_ENGLAND
    assert resolve_case("npcc").name == "npcc"
    assert resolve_case(str(load_case_spec("wecc").source)).name == "wecc"
    bare = resolve_case(str(NEW_ENGLAND.andes_case))   # an ANDES file: the New England lists
    assert bare.ev_buses == NEW_ENGLAND.ev_buses and not bare.checked
    assert bare.digest() == NEW_ENGLAND.digest()       # the same case, the same identity
    with pytest.raises(CaseError, match="grid case not found: nope.xlsx"):
        resolve_case("nope.xlsx")


def test_a_missing_case_file_is_one_line(tmp_path):
    with pytest.raises(CaseError, match="case file .*nope.yaml"):
        load_case_spec(tmp_path / "nope.yaml")


#: The New England lists as they were written in the code before the case file: the 19 load
#: buses and the attacked buses of attacks 1-3 and 4, as list or tuple literals.
OLD_LISTS = re.compile(r"[\[(]\s*3,\s*4,\s*(7,\s*8,\s*12|24,\s*29|18,\s*39)\b")
PACKAGE_DIRS = ("offline_synthesis", "evshield_base", "grid_sim_node", "observer_node",
                "defender_node", "cms_ocpp_bridge", "evcs_sim", "attacker_node", "evshield")


def test_no_new_england_bus_list_outside_the_case_file():
    hits = []
    for pkg in PACKAGE_DIRS:
        for f in (REPO / pkg).rglob("*"):
            if f.suffix not in (".py", ".yaml", ".yml") or f == REPO_CASE_FILE or "build" in f.parts \
                    or {"test", "tests"} & set(f.relative_to(REPO / pkg).parts):
                continue
            for n, line in enumerate(f.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
                if OLD_LISTS.search(line) and not line.lstrip().startswith("#"):
                    hits.append(f"{f.relative_to(REPO)}:{n}: {line.strip()}")
    assert not hits, "bus lists outside the case file:\n" + "\n".join(hits)


def test_an_xlsx_case_is_read_from_its_json_twin_with_the_same_data(tmp_path, monkeypatch):
    import json
    import math

    from offline_synthesis.cache import CACHE_ENV
    from offline_synthesis.case_spec import json_twin

    def params(ss):
        return {name: {p: [None if isinstance(v, float) and math.isnan(v) else v
                           for v in getattr(m, p).v] for p in m.params}
                for name, m in ss.models.items() if m.n}

    monkeypatch.setenv(CACHE_ENV, str(tmp_path))
    twin = json_twin(NEW_ENGLAND.andes_case)
    assert twin.parent == tmp_path / "andes-cases" and not twin.exists()
    first = NEW_ENGLAND.load_andes()                  # reads the xlsx, writes the twin
    assert twin.is_file()
    assert params(NEW_ENGLAND.load_andes()) == params(first)     # read back: the same data
    # the twin is what is read: a parameter changed in it shows in the loaded system
    data = json.loads(twin.read_text())
    data["GENROU"][0]["M"] = 12345.0
    twin.write_text(json.dumps(data))
    assert NEW_ENGLAND.load_andes().GENROU.M.v[0] == 12345.0
    # a twin that is not ANDES JSON: the xlsx is read and the twin written again
    twin.write_text("not json")
    assert params(NEW_ENGLAND.load_andes()) == params(first)
    assert json.loads(twin.read_text())["GENROU"][0]["M"] == first.GENROU.M.v[0]
    # another xlsx (the same case, one byte of its file changed) has another twin
    other = tmp_path / NEW_ENGLAND.andes_case.name
    other.write_bytes(NEW_ENGLAND.andes_case.read_bytes() + b"\0")
    assert json_twin(other) != twin and json_twin(other).parent == twin.parent
