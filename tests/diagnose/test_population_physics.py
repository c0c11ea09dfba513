"""Issue 13, part 4: a pinion effect the whole population shares, at one size, is a model error."""

from __future__ import annotations

from rackqc.pipeline.diagnose.population import diagnose_population


def report(serial: str, missing: dict[str, float], station: str = "EOL-1") -> dict:
    """A diagnosis report as to_dict gives it, reduced to what the population reads."""
    candidates = [{"effect": name, "params": {"e": size, "psi": 10.0}, "amplitude_params": ["e"],
                   "units": {"e": "um", "psi": "deg"}} for name, size in missing.items()]
    return {"gear_set": serial, "missing": list(missing), "candidates": candidates, "unexplained": [],
            "meta": {"station": station}}


def test_a_pinion_effect_at_one_size_in_most_gear_sets_is_flagged_as_a_model_error():
    steady = [report(f"S{i}", {"pinion_runout": 3.0 + 0.1 * (i % 3)}) for i in range(8)]
    group = diagnose_population(steady, by="station").groups[0]
    assert [w["effect"] for w in group["warnings"]] == ["pinion_runout"]
    assert "probably the baseline model" in group["warnings"][0]["description"]


def test_independent_pinions_or_a_few_gear_sets_are_not_flagged():
    spread = [report(f"S{i}", {"pinion_runout": 5.0 + 2.0 * i}) for i in range(8)]       # 5-19 µm
    assert diagnose_population(spread, by="station").groups[0]["warnings"] == []
    few = [report(f"S{i}", {"pinion_runout": 3.0}) for i in range(8)]
    few = few[:2] + [report(f"T{i}", {}) for i in range(6)]                              # 2 of 8
    assert diagnose_population(few, by="station").groups[0]["warnings"] == []
    bench = [report(f"S{i}", {"yoke_friction": 3.0}) for i in range(8)]                  # not pinion-locked
    assert diagnose_population(bench, by="station").groups[0]["warnings"] == []
