"""The pre-registration: generated from the parameters, required before a registered study's runs."""

import pytest

from uarl import artifacts, config
from uarl.analysis import prereg
from uarl.artifacts import ArtifactError
from uarl.paths import ROOT


def stats_power(n, decrease, sd):
    import math

    from uarl.analysis import stats

    return stats.power_paired_t(n, -math.log1p(-decrease), sd)


def _study(**prereg_options):
    return config.load("smoke", {**{f"prereg.{k}": v for k, v in prereg_options.items()}})


def test_the_protocol_is_generated_from_the_parameters():
    s = _study(pilot_sd_log_ratio=0.15, secondary=[["uncertainty_aware", "baseline"]], notes=["doses from the pilot"])
    text = prereg.render(s, "smoke")
    for c in s.conditions:
        assert f"| {c.name} | {c.kind} |" in text
    need = prereg.planned_seeds(s)
    assert need["superiority"] > 10 and need["tost"] > 10
    assert f"needs {need['superiority']}" in text and f"needs {need['tost']}" in text
    assert "- uncertainty_aware against baseline" in text and "- doses from the pilot" in text
    assert prereg.render(_study(pilot_sd_log_ratio=0.3), "smoke") != text  # other parameters, other protocol
    assert "FEWER than the" in text  # smoke's 2 seeds are not the >10 the tests need
    assert "2 seeds are too few for a paired t-test's power" in text
    from uarl.analysis.effects import detectable

    five = config.load("smoke", {"prereg.pilot_sd_log_ratio": 0.15, "run.seeds": list(range(5)),
                                 "risk_study.policy_seeds": [0]})
    res = detectable(5, 0.15)
    assert f"at 5 seeds the paired t-test detects a change beyond about -{res:.1%} with 80% power" in \
        prereg.render(five, "smoke")
    assert stats_power(5, res, 0.15) >= 0.8 > stats_power(5, res * 0.9, 0.15)  # the stated change is the 80% one
    enough = config.load("smoke", {"prereg.pilot_sd_log_ratio": 0.01, "run.seeds": list(range(8)),
                                   "risk_study.policy_seeds": [0]})
    assert "runs 8 paired seeds: enough for both" in prereg.render(enough, "smoke")


def test_a_registered_study_needs_its_committed_protocol(tmp_path):
    from types import SimpleNamespace

    s = _study(required=True)
    P = SimpleNamespace(figures=tmp_path)
    with pytest.raises(ArtifactError, match="no pre-registration"):
        prereg.require(s, P, "smoke")
    (tmp_path / prereg.FILE).write_text("# another protocol\n")
    with pytest.raises(ArtifactError, match="differs from the protocol"):
        prereg.require(s, P, "smoke")
    (tmp_path / prereg.FILE).write_text(prereg.render(s, "smoke"))
    with pytest.raises(ArtifactError, match="not committed"):  # outside the repository's tracked files
        prereg.require(s, P, "smoke")
    assert prereg.require(_study(), P, "smoke") is None  # a study that registers nothing


def test_records_must_descend_from_the_protocol_commit():
    head = artifacts.git_commit().replace("-dirty", "")
    first = prereg._git("rev-list", "--max-parents=0", "HEAD").splitlines()[0]
    assert prereg.committed_commit(ROOT / "README.md") is not None or prereg._git("status", "--porcelain", "README.md")
    assert prereg.check_records(first, [{"git_commit": head, "seed": 0, "params": {"condition": {"name": "a"}}}]) == []
    assert prereg.check_records(head, [{"git_commit": first, "seed": 1, "params": {"condition": {"name": "b"}}}]) == \
        [f"b_seed1 ({first[:8]})"]
    lost = "0123456789abcdef" * 2 + "01234567"  # a commit of a sitting whose commits never landed
    assert prereg.check_records(first, [{"git_commit": lost, "seed": 2, "params": {"condition": {"name": "c"}}},
                                        {"seed": 3, "params": {"condition": {"name": "d"}}}]) == \
        ["c_seed2 (01234567: not in this history)", "d_seed3 (no commit: not in this history)"]


def test_what_remains_is_costed_at_the_recorded_runs_own_costs_on_the_latest_machine():
    s = _study(parallel_runs=2)

    def rec(name, seed, cpu, ms, day):
        return {"params": {"condition": {"name": name}}, "seed": seed, "machine": {"cpu": cpu},
                "cpu_ms_per_transition": ms, "created": f"2026-01-0{day}T00:00:00+00:00"}

    net = {c.name for c in s.conditions if prereg.runs_network(c)}
    assert net == {"uncertainty_aware", "untrained"}
    recs = [rec("baseline", 0, "Intel", 10.0, 1), rec("uncertainty_aware", 0, "Intel", 30.0, 2),
            rec("constant", 0, "AMD", 14.0, 3), rec("constant", 1, "AMD", 16.0, 4)]
    left = prereg.remaining_hours(s, recs)
    # the latest record is on AMD: plain runs at its median (15 ms); no network run there, so every machine's (30 ms)
    assert (left["machine"], left["ms_plain"], left["ms_network"], left["cores"]) == ("AMD", 15.0, 30.0, 2)
    n_net = sum(len(s.seeds_of(c)) for c in s.conditions if c.name in net) - 1
    n_plain = sum(len(s.seeds_of(c)) for c in s.conditions if c.name not in net) - 3
    assert left["runs"] == n_net + n_plain
    assert left["hours"] == pytest.approx((n_net * 30.0 + n_plain * 15.0) * s.run.total_steps / 3.6e6 / 2)
    assert prereg.remaining_hours(s, []) is None  # nothing recorded: no cost measured
    assert prereg.remaining_hours(s, recs[1:2]) is None  # plain runs remain, none has a recorded cost
    every = [rec(c.name, k, "AMD", 10.0, 5) for c in s.conditions for k in s.seeds_of(c)]
    assert prereg.remaining_hours(s, every) is None  # nothing remains


def test_the_protocol_states_its_wall_time_from_the_measured_costs():
    s = _study(ms_per_transition=10.0, ms_per_transition_il=30.0, parallel_runs=2)
    il = sum(1 for c in s.conditions if c.risk is not None and c.risk.estimator in ("mc_dropout", "mc_dropout_last", "ensemble", "untrained"))
    n_seeds, steps = len(s.run.seeds), s.run.total_steps
    want = (il * 30.0 + (len(s.conditions) - il) * 10.0) * n_seeds * steps / 3.6e6 / 2
    assert il == 2 and prereg.planned_hours(s) == pytest.approx(want)  # uncertainty_aware and untrained run the IL
    assert "- compute: about" in prereg.render(s, "smoke") and "MORE than" not in prereg.render(s, "smoke")
    long = config.load("smoke", {"prereg.ms_per_transition": 10.0, "prereg.ms_per_transition_il": 30.0,
                                 "run.total_steps": 10_000_000})
    assert "MORE than 60 h: the primary pair and the positive control run first" in prereg.render(long, "smoke")
    assert prereg.planned_hours(_study()) is None and "- compute:" not in prereg.render(_study(), "smoke")


def test_every_name_a_committed_protocol_cites_still_imports():
    """A committed ``prereg.md`` is never rewritten, so every ``uarl.`` name it cites must keep resolving (the one place
    a history name such as ``uarl.analysis.edition`` may stay)."""
    import importlib
    import re

    from uarl.paths import ROOT

    files = sorted(ROOT.glob("figures/prereg.md")) + sorted(ROOT.glob("results/*/figures/prereg.md"))
    assert len(files) >= 2  # the second edition's and SAC's
    cited = {n.rstrip(".") for f in files for n in re.findall(r"\buarl(?:\.\w+)+", f.read_text())}
    assert "uarl.analysis.edition.dose_model" in cited
    for name in sorted(cited):
        parts = name.split(".")
        for i in range(len(parts), 0, -1):  # the longest importable module, then attributes
            try:
                obj = importlib.import_module(".".join(parts[:i]))
            except ModuleNotFoundError:
                continue
            for attr in parts[i:]:
                obj = getattr(obj, attr)  # AttributeError names what no longer resolves
            break
        else:
            raise AssertionError(f"{name}: cited by a committed prereg.md, imports nothing")
