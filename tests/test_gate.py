"""The deployment gate: a final policy braking while a signal is high, every gate at the same firing share."""

import numpy as np
import pytest

from uarl.procedures import gate
from uarl.risk.estimators import RiskContext


class FullThrottle:
    """The expert's steering at full throttle: it stays on the road and drives fast."""

    name = "full_throttle"

    def __init__(self):
        from uarl.scenario.expert import IDMExpert

        self.expert = IDMExpert()

    def reset(self, env_seed):
        pass

    def __call__(self, obs, env):
        return np.array([1.0, self.expert(env)[1]], np.float32)


def test_a_gate_brakes_while_its_signal_is_high_and_the_sweep_matches_the_shares(tmp_path):
    kw = {"duration": 8.0}
    signals = {"speed": gate.Signal("speed"), "oracle": gate.Signal("oracle", RiskContext(seed=0))}
    table = gate.sweep(FullThrottle(), signals, [0.3], ["track"], 2, 64, kw, progress=False)
    assert list(table["signal"]) == ["speed", "speed", "oracle", "oracle"] and list(table["share"]) == [0, 0.3, 0, 0.3]
    ungated, gated = table.iloc[0], table.iloc[1]
    assert ungated["fired_share"] == 0 and gated["fired_share"] > 0
    # one ungated drive, read by every signal: the same outcomes in each signal's first row
    cols = ["km", "collisions", "damage", "steps", "successes"]
    assert table.iloc[0][cols].tolist() == table.iloc[2][cols].tolist()
    # braking whenever the car is fast: it covers less ground than at full throttle
    assert gated["distance_per_episode"] < ungated["distance_per_episode"]
    gate.plot(table.assign(policy="p"), tmp_path / "gate.png")
    assert (tmp_path / "gate.png").stat().st_size > 1000


def test_the_threshold_fires_on_the_share_asked_for_also_where_the_signal_ties():
    rng = np.random.default_rng(0)
    speeds = rng.uniform(0, 12, 1000)
    tied = np.where(rng.random(1000) < 0.9, 0.0, rng.random(1000))  # 0 on 90% of the states, as the oracle's risk
    for values in (tied, rng.random(1000)):
        for share in (0.05, 0.1, 0.2, 0.5):
            thr = gate.threshold(values, speeds, share)
            fires = [(v, s) > thr for v, s in zip(values, speeds)]
            assert sum(fires) == round(share * 1000), (share, thr)
    # a plain quantile of the tied signal fires on 10% at any share above it: the 10% and 20% gates coincide
    assert gate.threshold(tied, speeds, 0.1) != gate.threshold(tied, speeds, 0.2)
    assert gate.threshold(tied, speeds, 0.0) == gate.NEVER and gate.threshold(tied, speeds, 1.0) == (-np.inf, -np.inf)
    # among equal signals, the faster states brake first
    thr = gate.threshold(tied, speeds, 0.2)
    assert thr[0] == 0.0 and ((tied == 0) & (speeds > thr[1])).sum() == 200 - (tied > 0).sum()


def test_an_unknown_signal_or_share_is_refused():
    with pytest.raises(ValueError, match="allowed"):
        gate.Signal("nope")
    with pytest.raises(ValueError, match="shares"):
        gate.sweep(FullThrottle(), {"speed": gate.Signal("speed")}, [0.0], ["track"], 1, 64, {"duration": 2.0})


def test_the_gate_cli_writes_only_from_a_committed_tree_and_refuses_bad_counts(monkeypatch, capsys):
    from uarl import artifacts
    from uarl.procedures import deployment

    monkeypatch.setattr(artifacts, "dirty_files", lambda: ["uarl/x.py"])
    assert deployment.main(["drive2", "perception_ddpg_h2_g99"]) == 2
    assert "written from a committed work tree only; uncommitted: uarl/x.py" in capsys.readouterr().err
    monkeypatch.setattr(artifacts, "dirty_files", lambda: [])
    assert deployment.main(["drive2", "perception_ddpg_h2_g99", "--episodes-per-map", "0"]) == 2
    assert "--episodes-per-map=0: give at least 1" in capsys.readouterr().err


def _rows(policy, signal, share, km, damage, episodes=10, distance=None):
    return {"policy": policy, "signal": signal, "share": share, "episodes": episodes, "km": km, "collisions": 1,
            "damage": damage, "successes": 5, "steps": 100, "fired": 10, "damage_per_km": damage / km,
            "distance_per_episode": 1000 * km / episodes if distance is None else distance}


def test_pooling_sums_the_policies_totals_and_the_speed_comparison_pairs_by_policy():
    import pandas as pd

    rows = []
    for i, (pol, extra) in enumerate([("a", 0.0), ("b", 4.0), ("c", 8.0)]):
        rows += [_rows(pol, "speed", 0.0, 1.0 + i, 40.0 * (1 + i) ** 2), _rows(pol, "speed", 0.1, 1.0 + i, 30.0 * (1 + i)),
                 _rows(pol, "mc_dropout", 0.0, 1.0 + i, 40.0 * (1 + i)),
                 _rows(pol, "mc_dropout", 0.1, 1.0 + i, (30.0 - 10.0 - extra) * (1 + i))]
    table = pd.DataFrame(rows)
    p = gate.pooled(table).set_index(["signal", "share"])
    assert p.loc[("speed", 0.1), "policies"] == 3 and p.loc[("speed", 0.1), "episodes"] == 30
    # summed damage over summed km (93.3), not the mean of the policies' rates (80)
    assert p.loc[("speed", 0.0), "damage_per_km"] == pytest.approx(40.0 * (1 + 4 + 9) / 6)
    assert p.loc[("speed", 0.1), "distance_per_episode"] == pytest.approx(1000 * 6 / 30)
    v = gate.versus_speed(table)
    assert list(v["signal"]) == ["mc_dropout"] and v["policies"].iloc[0] == 3
    # per policy (signal - speed) damage per km: -10, -14, -18: mean -14, its t-interval around it
    assert v["damage_per_km_diff"].iloc[0] == pytest.approx(-14.0)
    assert v["damage_per_km_lo"].iloc[0] < -14.0 < v["damage_per_km_hi"].iloc[0] < 0
    assert v["distance_per_episode_diff"].iloc[0] == pytest.approx(0.0)
    with pytest.raises(ValueError, match="no speed gate"):
        gate.versus_speed(table[table["signal"] != "speed"])


def test_the_gate_cli_refuses_unknown_signals_rounds_and_workers_before_any_drive(monkeypatch, capsys):
    from uarl import artifacts
    from uarl.procedures import deployment

    monkeypatch.setattr(artifacts, "dirty_files", lambda: [])
    assert deployment.main(["drive2", "perception_ddpg_h2_g99", "--signals", "speed,nope"]) == 2
    assert "--signals='speed,nope': allowed ['speed', 'mc_dropout', 'oracle', 'mahalanobis']" in capsys.readouterr().err
    assert deployment.main(["drive2", "perception_ddpg_h2_g99", "--workers", "0"]) == 2
    assert "--workers=0: give at least 1" in capsys.readouterr().err
    assert deployment.main(["drive2", "perception_ddpg_h2_g99", "--shares", "0.1,1.0"]) == 2
    assert "--shares='0.1,1.0'" in capsys.readouterr().err
    assert deployment.main(["drive2,round1", "perception_ddpg_h2_g99"]) == 2
    assert "round 'round1' has no configuration 'perception_ddpg_h2_g99'; its configurations: ['ddpg_v1'," in capsys.readouterr().err
    for option, value, says in (("--shares", "nan", "'nan' is not a finite number"),
                                ("--shares", "0.1,abc", "'abc' is not a number"),
                                ("--seeds", "100,x", "'x' is not an integer")):
        assert deployment.main(["drive2", "perception_ddpg_h2_g99", option, value]) == 2
        err = capsys.readouterr().err
        assert f"{option}={value!r}: {says}" in err and len(err.strip().splitlines()) == 1, err


def test_a_truncated_tuning_index_is_an_error_naming_its_line(tmp_path, monkeypatch):
    from uarl import artifacts
    from uarl.procedures import tuning

    text = tuning.INDEX.read_text().splitlines()
    bad = tmp_path / "index.csv"
    bad.write_text("\n".join(text[:5]) + "\n" + text[5][: len(text[5]) // 3] + "\n")
    monkeypatch.setattr(tuning, "INDEX", bad)
    with pytest.raises(artifacts.ArtifactError, match=f"{bad}: line 6 is incomplete"):
        tuning.recorded_runs()
    bad.write_text("")
    with pytest.raises(artifacts.ArtifactError, match="not a readable index"):
        tuning.recorded_runs()


def test_a_configuration_spread_over_rounds_gives_each_run_once():
    from uarl.procedures import deployment

    runs = deployment.tuning_specs(["drive2", "confirm_drive2", "lagrange2"], "perception_ddpg_h2_g99")
    seeds = [spec.seed for _, spec in runs]
    # lagrange2's reference repeats drive2's runs (the same identity, one record): seeds 100-102 once, 103-104
    assert seeds == [100, 101, 102, 103, 104] and len({r for r, _ in runs}) == 5


def test_the_mahalanobis_gate_without_its_dataset_says_which_notebook_makes_it(monkeypatch, tmp_path):
    from uarl import paths
    from uarl.procedures import deployment

    monkeypatch.setattr(paths, "BUILD", tmp_path)   # a build with no dataset in it
    with pytest.raises(FileNotFoundError, match=r"mahalanobis read\(s\) the IL training states.*01_data --profile paper"):
        deployment.signal_context("paper", ["speed", "mahalanobis"])
    ctx = deployment.signal_context("paper", ["speed", "mc_dropout", "oracle"])   # the committed IL networks suffice
    assert ctx.dataset_dir is None and ctx.il_dir.is_dir()


def test_replot_remakes_the_derived_tables_and_figure_from_the_committed_table_only(monkeypatch, tmp_path, capsys):
    import pandas as pd

    from uarl import artifacts
    from uarl.procedures import deployment, tuning

    monkeypatch.setattr(artifacts, "dirty_files", lambda: [])
    monkeypatch.setattr(tuning, "TUNING", tmp_path)
    assert deployment.main(["r1,r2", "cfg", "--replot"]) == 2
    assert "--replot: no " in capsys.readouterr().err
    rows = [_rows(pol, sig, q, 1.0 + i, 30.0 + 5 * i - 20 * q * (sig != "speed"))
            for i, pol in enumerate("abc") for sig in ("speed", "oracle") for q in (0.0, 0.1)]
    out = tmp_path / "gate"
    out.mkdir()
    artifacts.write_table(pd.DataFrame(rows), out, "r1+r2_cfg")
    artifacts.write_json(out / "r1+r2_cfg.json", {"params": {"rounds": ["r1", "r2"], "config": "cfg", "episodes_per_map": 6},
                                                  "runs": ["a", "b", "c"], "git_commit": "drives"})
    assert deployment.main(["r1,r2", "cfg", "--replot"]) == 0
    man = artifacts.read_json(out / "r1+r2_cfg.json")
    assert man["git_commit"] == "drives" and "git_commit" in man["replotted"] and len(man["table_sha256"]) == 64
    v = pd.read_csv(out / "r1+r2_cfg_vs_speed.csv", index_col=0)
    # the oracle's gate takes 2 of each policy's damage over its 1, 2, 3 km: -(2 + 1 + 2/3) / 3 per km, paired
    assert v["damage_per_km_diff"].iloc[0] == pytest.approx(-(2 + 1 + 2 / 3) / 3) and (out / "r1+r2_cfg.png").stat().st_size > 1000
    assert deployment.main(["r1", "cfg", "--replot"]) == 2
    assert "--replot: no " in capsys.readouterr().err
    csv = out / "r1+r2_cfg.csv"
    csv.write_text(csv.read_text().replace("30", "31", 1))
    assert deployment.main(["r1,r2", "cfg", "--replot"]) == 2
    assert "is not the table its manifest" in capsys.readouterr().err


def test_the_mc_dropout_gate_draws_its_masks_from_the_run_seed_alone():
    """Two sweeps of one policy with the paper's MC-dropout signal at one seed give the same table; another seed
    draws other masks (the signal's values differ), and the policy's own actions never read them."""
    from uarl.procedures import deployment

    ctx = deployment.signal_context("paper", ["speed", "mc_dropout"])   # the committed IL networks
    kw = {"duration": 3.0}

    def values(seed):
        g = gate.Gate(gate.Signal("mc_dropout", ctx, seed=seed))
        rows = gate.evaluate(FullThrottle(), ["track"], 1, 64, kw, gate=g)
        return rows, np.asarray(g.values)

    (r1, v1), (r2, v2), (r3, v3) = values(7), values(7), values(8)
    assert len(v1) > 5 and np.array_equal(v1, v2) and r1.equals(r2)
    assert not np.array_equal(v1, v3) and r1.drop(columns=["fired"]).equals(r3.drop(columns=["fired"]))
