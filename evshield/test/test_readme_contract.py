"""The READMEs show the topic contract and the scenario schema as the code renders them."""

from pathlib import Path

from evshield_base.contract import contract_markdown

README = Path(__file__).resolve().parents[2] / "README.md"


def test_readme_shows_the_contract_table():
    text = README.read_text(encoding="utf-8")
    begin, end = "<!-- contract:begin -->\n", "\n<!-- contract:end -->"
    assert begin in text and end in text
    shown = text[text.index(begin) + len(begin):text.index(end)]
    assert shown.strip() == contract_markdown().strip()


def test_evshield_readme_shows_the_scenario_schema():
    from evshield.scenario import schema_markdown

    text = (README.parent / "evshield" / "README.md").read_text(encoding="utf-8")
    assert schema_markdown().strip() in text
