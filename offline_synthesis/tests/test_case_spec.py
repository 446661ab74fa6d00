"""A case is data: the New England case file, its checks, and no bus list left in the code."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

from offline_synthesis.case_spec import NEW_ENGLAND, load_case_spec, parse_case_spec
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
    (lambda d: d["loads_mw"].update({7: -1.0}), "bus 7: expected a load >= 0"),
    (lambda d: d.update(fleet={"total_mw": 10.0, "split": "random"}), "fleet.split"),
], ids=["unknown-ev-bus", "repeated", "empty", "unknown-key", "no-loads", "negative-load",
        "bad-split"])
def test_bad_case_files_are_one_line_errors(change, message):
    data = yaml.safe_load(CASE_FILE.read_text())
    change(data)
    with pytest.raises(CaseError, match=message) as err:
        parse_case_spec(data, CASE_FILE)
    assert "\n" not in str(err.value)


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
