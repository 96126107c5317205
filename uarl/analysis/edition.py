"""A name the committed pre-registrations cite, kept importing (``tests/test_prereg.py`` imports every ``uarl.``
name a committed ``prereg.md`` cites): ``figures/prereg.md`` and ``results/paper_sac/figures/prereg.md`` name
``uarl.analysis.edition.dose_model``, which lives in ``uarl.analysis.dose`` now. Nothing else belongs here."""

from uarl.analysis.dose import dose_model  # noqa: F401
