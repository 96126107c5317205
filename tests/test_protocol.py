"""The protocols are declarations (``uarl.analysis.protocol``): 07 runs what they list, with no switch on their name."""

from types import SimpleNamespace

import pytest

from uarl.analysis import answer, ledger
from uarl.analysis.protocol import PROTOCOLS, Analysis
from uarl.analysis.sections import CLAIMS, SECTIONS


def test_every_protocol_declares_known_analyses_and_claims_and_the_registered_one_extends_the_first():
    assert set(PROTOCOLS) == {"exploratory", "registered"}
    for p in PROTOCOLS.values():
        assert set(p.sections) <= set(SECTIONS) and len(set(p.sections)) == len(p.sections), p.name
        assert set(p.claims) <= set(CLAIMS), p.name
        assert p.sections[-1] == "manifest" and p.sections.index("ledger") < p.sections.index("manifest")  # reads the tables
    first, reg = PROTOCOLS["exploratory"].sections, PROTOCOLS["registered"].sections
    assert [s for s in reg if s in first] == list(first)  # every analysis of the first study, in its order
    assert set(reg) - set(first) == {"dose_model", "protocol_state", "secondary", "positive_control", "on_policy_dose",
                                     "deployment", "mechanism", "claims_changed"}
    assert not set(PROTOCOLS["exploratory"].claims) & set(PROTOCOLS["registered"].claims)
    assert PROTOCOLS["registered"].fitted_dose and not PROTOCOLS["exploratory"].fitted_dose
    assert all(SECTIONS[s].title for s in reg)


def test_the_protocol_says_which_answer_and_which_imbalance_claim():
    A = SimpleNamespace(exploratory_answer="first line\nsecond line", registered_answer="# registered\n")
    text = PROTOCOLS["exploratory"].answer(A)
    assert text == answer.exploratory_text(A.exploratory_answer) and text.splitlines()[2:] == ["- first line", "- second line"]
    assert PROTOCOLS["registered"].answer(A) == "# registered\n"
    assert PROTOCOLS["exploratory"].imbalance is ledger.imbalance_claim
    assert PROTOCOLS["registered"].imbalance is ledger.imbalance_by_construction_claim


def test_answer_md_is_written_atomically_with_the_text_given(tmp_path):
    assert answer.write(tmp_path, "# x\n") == "# x\n" == (tmp_path / "answer.md").read_text()
    assert not list(tmp_path.glob(".*partial*"))


def test_the_marks_follow_the_protocol():
    rows = [{"claim": "c", "ours": "1", "verdict": "reproduced", "why": "", "source": "steps.parquet of the runs"},
            {"claim": "t", "ours": "1", "verdict": "reproduced", "why": "", "source": "figures/table1_mc_dropout.csv"}]
    A = SimpleNamespace(study=SimpleNamespace(run=SimpleNamespace(seeds=[0, 1, 2])))
    marked = PROTOCOLS["exploratory"].marks(A, rows)
    assert marked[0]["verdict"].startswith("interim (3 of 10 seeds)") and marked[1] == rows[1]


def test_an_analysis_refuses_a_protocol_it_does_not_declare():
    S = SimpleNamespace(study=SimpleNamespace(results=SimpleNamespace(protocol="edition3")), P=None)
    with pytest.raises(ValueError, match="results.protocol='edition3': allowed \\['exploratory', 'registered'\\]"):
        Analysis(S, "smoke")
