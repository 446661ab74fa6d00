"""rosnode.profiled: a cProfile of the block into <EVSHIELD_PROFILE>/<prog>.prof, or nothing."""

import pstats

from evshield_base import rosnode as ru


def busy() -> int:
    return sum(i * i for i in range(20_000))


def test_the_profile_names_what_ran_in_the_block(tmp_path, monkeypatch):
    monkeypatch.setenv("EVSHIELD_PROFILE", str(tmp_path))
    with ru.profiled("some_node"):
        busy()
    stats = pstats.Stats(str(tmp_path / "some_node.prof")).stats
    assert any(func == "busy" for (_file, _line, func) in stats)


def test_without_the_variable_nothing_is_written(tmp_path, monkeypatch):
    monkeypatch.delenv("EVSHIELD_PROFILE", raising=False)
    monkeypatch.chdir(tmp_path)
    with ru.profiled("some_node"):
        busy()
    assert list(tmp_path.iterdir()) == []
