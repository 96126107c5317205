"""Bad input fails before any work, naming the file, the parameter and what is allowed."""

import subprocess
import sys

import numpy as np
import pytest

from uarl import config
from uarl.config import ConfigError


def test_profiles_validate_and_keep_the_heldout_map_out_of_training():
    for profile in ("smoke", "pilot", "paper", "v1"):
        s = config.load(profile)
        assert s.env.heldout_map not in s.env.train_maps
        assert s.run.n_envs % len(s.env.train_maps) == 0
    assert config.Study().env.train_maps == ("track", "oval")  # the one default


@pytest.mark.parametrize(
    "overrides, match",
    [
        ({"algo.lr": 1e-4}, r"smoke\.yaml.*'algo\.lr' is not a parameter.*learning_rate"),
        ({"data.episodes": 3}, r"'data\.episodes' is not a parameter.*episodes_per_map"),
        ({"profile": "paper"}, r"'profile' cannot be overridden"),
        ({"run.seeds": [-1]}, r"run\.seeds\.0=-1.*greater than or equal to 0"),
        ({"run.seeds": [1.5]}, r"run\.seeds\.0=1\.5.*integer"),
        ({"algo.batch_size": 2.5}, r"algo\.batch_size=2\.5.*integer"),
        ({"data.duration": float("nan")}, r"data\.duration=nan.*finite"),
        ({"run.duration": float("inf")}, r"run\.duration=inf.*finite"),
        ({"reward.l_coll": True}, r"reward\.l_coll=True.*not a boolean"),
        ({"env.train_maps": []}, r"train_maps: give at least one map"),
        ({"env.train_maps": ["track", "moon"]}, r"env\.train_maps\.1='moon'.*'track', 'large' or 'oval'"),
        ({"env.train_maps": ["track", "large"]}, r"heldout_map='large' is also in train_maps"),
        ({"run.n_envs": 3}, r"run\.n_envs=3: must be a multiple of the 2 training maps"),
        ({"conditions": [{"name": "a", "l_risk": 0.1, "risk": {"estimator": "mc_dropout", "params": {"N": 2.7}}}]},
         r"estimator 'mc_dropout': N=2\.7.*integer"),
        ({"conditions": [{"name": "a", "l_risk": 0.1, "risk": {"estimator": "crystal_ball"}}]},
         r"estimator='crystal_ball'.*allowed.*mc_dropout"),
        ({"conditions": [{"name": "a", "l_risk": 0.1}]}, r"give both"),
        ({"results.compare_to": "nobody"}, r"compare_to='nobody': not a condition"),
        ({"risk_study.signals": [{"estimator": "mc_dropout"}, {"estimator": "mc_dropout", "params": {"N": 5}}]},
         r"smoke\.yaml.*signals: estimator\(s\) \['mc_dropout'\] listed twice"),
        ({"conditions": [{"name": "m", "l_risk": 0.1, "risk": {"estimator": "mahalanobis"}}]},
         r"estimator 'mahalanobis' is a risk-study signal.*allowed: \['constant'"),
    ],
)
def test_bad_overrides_fail_with_file_parameter_and_allowed_values(overrides, match):
    with pytest.raises(ConfigError, match=match):
        config.load("smoke", overrides)


def test_override_values_are_typed_by_their_declared_field():
    s = config.load("smoke", {"algo.learning_rate": config.parse_override("1e-4"), "run.seeds": config.parse_override("[0, 1]")})
    assert s.algo.learning_rate == 1e-4 and isinstance(s.algo.learning_rate, float)
    assert s.run.seeds == (0, 1)
    assert config.load("smoke", {"reward.l_task": np.float32(2.0)}).reward.l_task == 2.0  # numpy numbers are numbers


def test_unknown_keys_in_a_profile_file_are_errors(tmp_path, monkeypatch):
    monkeypatch.setattr(config, "PARAMS", tmp_path)
    (tmp_path / "typo.yaml").write_text("seed: 0\ncommon: {maps: [track]}\n")
    with pytest.raises(ConfigError, match=r"typo\.yaml: common=.*unknown parameter.*parameters of the study"):
        config.load("typo")
    (tmp_path / "nested.yaml").write_text("algo: {bufer_size: 10}\n")
    with pytest.raises(ConfigError, match=r"algo\.bufer_size=10: unknown parameter.*buffer_size"):
        config.load("nested")
    (tmp_path / "list.yaml").write_text("- a\n- b\n")
    with pytest.raises(ConfigError, match=r"list\.yaml: must be a mapping of sections"):
        config.load("list")
    with pytest.raises(ConfigError, match=r"profile='nope'.*known profiles"):
        config.load("nope")


def test_notebook_cli_rejects_a_bad_parameter_before_running():
    out = subprocess.run([sys.executable, "-m", "uarl.notebook", "01_data", "--profile", "smoke", "-p", "data.episodez", "3"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "'data.episodez' is not a parameter" in out.stderr and "episodes_per_map" in out.stderr
    out = subprocess.run([sys.executable, "-m", "uarl.notebook", "01_data", "--profile", "smoke", "-p", "profile", "paper"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "'profile' cannot be overridden" in out.stderr


def test_paper_profile_refuses_a_dirty_work_tree(monkeypatch):
    from uarl import artifacts

    monkeypatch.setattr(artifacts, "dirty_files", lambda: ["uarl/rl/train.py"])
    with pytest.raises(artifacts.ArtifactError, match=r"profile 'paper' refuses to write from a dirty work tree \(uarl/rl/train\.py"):
        artifacts.require_clean_tree("paper")
    art = artifacts.Artifact(root=artifacts.ROOT / "build" / "never", name="x", kind="x", params={}, profile="paper", require_clean=True)
    with pytest.raises(artifacts.ArtifactError, match="dirty work tree"):
        with art.build():
            pass
    assert not art.dir.exists()


@pytest.mark.parametrize("override, message", [
    ({"results.primary_treatment": "uncertainty_awre"}, r"results.primary_treatment=\['uncertainty_awre'\].*allowed: \['baseline', 'uncertainty_aware'\]"),
    ({"results.primary_treatment": "uncertainty_aware", "results.primary_controls": ["constant"]}, r"results.primary_controls=\['constant'\]"),
    ({"results.primary_controls": ["baseline"]}, "primary_controls needs results.primary_treatment"),
    ({"risk_study.policy_conditions": ["nope"]}, r"risk_study.policy_conditions=\['nope'\]"),
    ({"risk_study.policy_seeds": [7]}, r"risk_study.policy_seeds=\[7\]: \[7\] not in run.seeds"),
    ({"results.speed_bins": [0, 5, 5]}, r"results.speed_bins=\[0.0, 5.0, 5.0\]: give at least two increasing edges"),
])
def test_study_cross_references_are_checked_before_any_work(override, message):
    with pytest.raises(config.ConfigError, match=message):
        config.load("smoke", {"conditions": [{"name": "baseline"}, {"name": "uncertainty_aware", "l_risk": 0.02,
                                                                   "risk": {"estimator": "mc_dropout"}}],
                              "risk_study.policy_conditions": None, "results.primary_treatment": None,
                              "results.primary_controls": [], **override})


def test_a_key_given_twice_in_a_params_file_is_an_error(tmp_path, monkeypatch):
    from uarl import config

    (tmp_path / "twice.yaml").write_text("algo:\n  gamma: 0.9\n  tau: 0.01\n  gamma: 0.95\n")
    monkeypatch.setattr(config, "PARAMS", tmp_path)
    with pytest.raises(config.ConfigError, match=r"twice\.yaml: not valid YAML .*duplicate key 'gamma'"):
        config.load("twice")


@pytest.mark.parametrize("spec", [
    {"reward": {"l_task": "0.1"}},
    {"conditions": [{"name": "aware", "l_risk": 0.02, "risk": {"estimator": "mc_dropout", "params": {"N": "20"}}}]},
    {"conditions": [{"name": "o", "l_risk": 0.02, "risk": {"estimator": "oracle", "params": {"ttc_scale": True}}}]},
    {"conditions": [{"name": "o", "l_risk": 0.02, "risk": {"estimator": "oracle", "params": {"ttc_scale": float("inf")}}}]},
])
def test_numbers_are_strict_everywhere(spec):
    from uarl import config

    with pytest.raises(config.ConfigError, match="not a string|not a boolean|finite"):
        config.validate({"results": {"compare_to": (spec.get("conditions") or [{"name": "baseline"}])[0]["name"]}, **spec})


def test_reward_coefficients_refuse_numeric_strings():
    from pydantic import ValidationError

    from uarl.rl.reward import RewardCoefficients

    with pytest.raises(ValidationError, match="not a string"):
        RewardCoefficients(l_task="0.1")
    assert RewardCoefficients(l_task=0.1).l_task == 0.1


def test_a_conditions_role_is_declared_data_and_not_part_of_a_runs_identity():
    from types import SimpleNamespace

    from uarl import pipeline

    cond = {"name": "c", "l_risk": 0.02, "risk": {"estimator": "constant"}}
    plain = config.validate({"conditions": [cond], "results": {"compare_to": "c"}})
    declared = config.validate({"conditions": [{**cond, "role": "placebo"}], "results": {"compare_to": "c"}})
    assert plain.conditions[0].kind == "dose" and declared.conditions[0].kind == "placebo"  # the estimator's, or declared
    P = SimpleNamespace(profile="t", rl="rl", require_clean=False)
    inputs = {"calibration": SimpleNamespace(content_hash="x")}
    assert pipeline.rl_run(plain, P, plain.conditions[0], 0, inputs).key == \
        pipeline.rl_run(declared, P, declared.conditions[0], 0, inputs).key
    with pytest.raises(ConfigError, match="role"):
        config.validate({"conditions": [{**cond, "role": "treatmnt"}], "results": {"compare_to": "c"}})


def test_publishing_is_a_declared_property_of_the_profile(tmp_path, monkeypatch):
    from uarl import paths

    assert paths.paths("paper").publish and paths.paths("paper").require_clean
    assert paths.paths("paper").figures == paths.ROOT / "figures"
    assert paths.paths("v1").figures == paths.ROOT / "results" / "v1" / "figures" and paths.paths("v1").publish
    assert paths.paths("v1").records == paths.ROOT / "results" / "v1" / "runs"
    assert not paths.paths("smoke").publish and paths.paths("smoke").figures.is_relative_to(paths.BUILD)
    with pytest.raises(ConfigError, match="'publish' cannot be overridden"):
        config.load("smoke", {"publish": True})


def test_a_profiles_declarations_follow_its_file_when_it_changes(tmp_path, monkeypatch):
    """The top level of a parameters file is parsed once per content, never kept past an edit."""
    from uarl import paths

    monkeypatch.setattr(paths, "ROOT", tmp_path)
    (tmp_path / "params").mkdir()
    f = tmp_path / "params" / "mine.yaml"
    f.write_text("publish: true\nfigures_dir: out\n")
    assert paths.publishes("mine") and paths.figures_dir("mine") == tmp_path / "out"
    paths._top_level("mine")["publish"] = False  # a caller's copy: the cached parse is untouched
    assert paths.publishes("mine")
    f.write_text("publish: false\n")
    assert not paths.publishes("mine") and paths.figures_dir("mine") == tmp_path / "figures"
    f.unlink()
    assert not paths.publishes("mine")


def test_the_defaults_are_the_fast_path_and_every_committed_profile_pins_the_second_editions_numerics():
    """Issue 18 made the bench's fast path the defaults (bf16 compiled encoder, batched risk forwards, MC dropout in
    FastMC's operations, placebos calibrated with it). Every committed profile writes the second edition's numerics
    out in its params file, so its runs keep their behaviour and their keys (the committed records' keys:
    test_replay, and test_the_second_editions_records_keep_their_keys)."""
    import yaml

    from uarl.precision import resolve_dtype

    d = config.Study()
    here = resolve_dtype("auto")  # bf16 where this machine has bf16 units (test_the_default_precision_is_the_machines)
    assert (d.algo.encoder_compile, d.algo.encoder_dtype, d.run.risk_schedule, d.calibration.estimator, d.calibration.dtype) == (
        True, here, "aligned", "mc_dropout_fast", here)
    aware = [c.risk for c in d.conditions if c.risk is not None]
    assert [(r.estimator, r.params["compile"], r.params["dtype"]) for r in aware] == [("mc_dropout_fast", True, here)]
    profiles = sorted(p.stem for p in config.PARAMS.glob("*.yaml"))
    assert {"v1", "paper", "paper_sac", "smoke", "pilot"} <= set(profiles)
    for name in profiles:
        raw, study = yaml.safe_load((config.PARAMS / f"{name}.yaml").read_text()), config.load(name)
        for section, values in config.EDITION2_NUMERICS.items():
            assert {k: raw.get(section, {}).get(k) for k in values} == values, (name, section)  # written out, not inherited
            assert {k: getattr(getattr(study, section), k) for k in values} == values, (name, section)
        assert "conditions" in raw and all(c.risk is None or c.risk.estimator != "mc_dropout_fast" for c in study.conditions), name


@pytest.mark.parametrize("bf16_units", [True, False])
def test_the_default_precision_is_the_machines_and_its_identity_names_it(monkeypatch, bf16_units):
    """``auto`` (the default of ``algo.encoder_dtype``, ``mc_dropout_fast``'s ``dtype`` and ``calibration.dtype``) is
    resolved when the parameters are validated: bf16 where the machine has bf16 units (Intel Xeon with AMX), float32
    where it has none (an AMD EPYC with AVX2 only, where bf16 ran 6x slower). The resolved precision is what a run's
    identity names, so the two machines' default runs are other runs with other keys; the committed profiles pin
    theirs and keep one identity on both."""
    from uarl import precision
    from uarl.behaviour import identity

    monkeypatch.setattr(precision, "native_bf16", lambda prefer="auto": bf16_units)
    want = "bfloat16" if bf16_units else "float32"
    default_aware = next(c for c in config.Study().conditions if c.risk is not None).model_dump(mode="json")
    default_aware["risk"]["params"] = {k: v for k, v in default_aware["risk"]["params"].items() if k != "dtype"}
    d = config.validate({"algo": {}, "calibration": {}, "conditions": [{"name": "baseline"}, default_aware]})  # validated here
    aware = d.conditions[1].risk
    assert (d.algo.encoder_dtype, aware.params["dtype"], d.calibration.dtype) == (want, want, want)
    assert ("encoder_dtype" in identity(d.algo)) is bf16_units  # float32 is the old value: out of the identity
    assert identity(aware)["params"]["dtype"] == want and identity(d.calibration)["dtype"] == want
    explicit = config.validate({"algo": {"encoder_dtype": "float32"}, "calibration": {"dtype": "bfloat16"}})
    assert (explicit.algo.encoder_dtype, explicit.calibration.dtype) == ("float32", "bfloat16")  # given: as given
    assert config.validate({"algo": {"encoder": "cnn"}}).algo.encoder_dtype == "float32"  # not used: the old value
    # the paper's calibration (mc_dropout, float32) leaves the option out of its identity on either machine
    paper = config.load("paper")
    assert paper.calibration.dtype == "float32" and "dtype" not in identity(paper.calibration)
    assert [s.params["dtype"] for s in paper.risk_study.signals if s.estimator == "mc_dropout_fast"] == ["bfloat16"]
    with pytest.raises(ConfigError, match=r"calibration=.*dtype='bfloat16' is an option of estimator 'mc_dropout_fast' only"):
        config.validate({"calibration": {"estimator": "mc_dropout", "dtype": "bfloat16"}})
    with pytest.raises(ConfigError, match=r"encoder_dtype.*'auto', 'float32' or 'bfloat16'"):
        config.validate({"algo": {"encoder_dtype": "fp16"}})


def test_resolve_dtype_follows_the_device():
    """``auto`` is bf16 exactly where torch's oneDNN has bf16 kernels (read from /proc/cpuinfo without torch)."""
    from uarl import precision

    assert precision.resolve_dtype("float32") == "float32" and precision.resolve_dtype("bfloat16") == "bfloat16"
    assert precision.resolve_dtype("auto") == ("bfloat16" if precision.native_bf16() else "float32")
    import torch

    assert precision.native_bf16("cpu") == precision.cpu_bf16() == bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    with pytest.raises(ValueError, match=r"dtype='half': allowed \['auto', 'bfloat16', 'float32'\]"):
        precision.resolve_dtype("half")


def test_the_second_editions_records_keep_their_keys():
    """Changing the defaults left every committed second-edition record under the key its profile computes."""
    from pathlib import Path

    from uarl import records
    from uarl.paths import paths

    P = paths("paper")
    recorded = {p.name for p in Path(P.records).iterdir() if (p / "manifest.json").exists()}
    specs = records.recorded_specs(config.load("paper"), P, partial=True)
    assert recorded and {s.artifact.dir.name for s in specs} == recorded


def test_il_feature_options_beside_the_cnn_encoder():
    """Unset (the defaults) or at the value the profiles pin they do not apply and leave the identity alone; set to
    anything else beside ``encoder: cnn`` they are refused."""
    from uarl.behaviour import identity

    plain = config.validate({"algo": {"encoder": "cnn"}})
    pinned = config.validate({"algo": {"encoder": "cnn", **config.EDITION2_NUMERICS["algo"]}})
    assert identity(plain.algo) == identity(pinned.algo) and "encoder_dtype" not in identity(plain.algo)
    with pytest.raises(ConfigError, match="encoder_compile=True is an option of encoder 'il_features' only"):
        config.validate({"algo": {"encoder": "cnn", "encoder_compile": True}})


def test_a_record_that_leaves_out_a_moved_default_means_its_old_value():
    """Records (manifests, run identities) leave out an option at its old value; read back (``recorded=True``) it
    keeps that value, not the default it has since: the committed 04 manifest of the second edition still
    matches the paper profile (07 reads its tables), and the goldens replay."""
    import json

    from uarl.behaviour import identity
    from uarl.paths import ROOT

    old = config.validate({"ddpg": {"gamma": 0.9}}, "a record", recorded=True)  # the first study's section name too
    assert (old.algo.gamma, old.algo.encoder_compile, old.algo.encoder_dtype, old.run.risk_schedule,
            old.calibration.estimator) == (0.9, False, "float32", "episode", "mc_dropout")
    assert config.validate({"algo": {"gamma": 0.9}}).algo.encoder_compile is True  # parameters: the default
    assert config.validate({"algo": {"encoder_dtype": "bfloat16"}}, recorded=True).algo.encoder_dtype == "bfloat16"
    man = json.loads((ROOT / "figures" / "manifests" / "04_risk_signals.json").read_text())
    assert "estimator" not in man["params"]["calibration"]  # written before the option existed
    made, paper = config.validate(man["params"], "04's manifest", recorded=True), config.load("paper")
    assert identity(made.calibration) == identity(paper.calibration) and identity(made.algo) == identity(paper.algo)


def test_the_old_edition_option_reads_from_manifests_and_is_refused_in_new_parameters():
    """``results.edition`` became ``results.protocol`` (an edition is its protocol, not a number): the manifests
    written before (01-04's, read back by 07's ledger) mean what they meant; new parameters name the new option."""
    from uarl import config

    old = config.validate({"results": {"edition": 1}}, "manifest.json", recorded=True)
    assert old.results.protocol == "exploratory"
    assert config.validate({"results": {"edition": 2}}, "m", recorded=True).results.protocol == "registered"
    with pytest.raises(config.ConfigError, match=r"params/x.yaml: results.edition is now results.protocol .*allowed: \['exploratory', 'registered'\]"):
        config.validate({"results": {"edition": 1}}, "params/x.yaml")
    with pytest.raises(config.ConfigError, match="results.edition=3: allowed"):
        config.validate({"results": {"edition": 3}}, "m", recorded=True)
    assert config.load("v1").results.protocol == "exploratory" and config.load("paper").results.protocol == "registered"
