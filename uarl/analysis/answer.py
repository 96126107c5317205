"""``answer.md``, the study's answer in words: written once, by what the profile's protocol asks
(``results.protocol``). ``exploratory`` (the first study): the primary comparison and each signal against the
speed penalty's curve (``uarl.analysis.study.answer``). ``registered`` (a pre-registered edition): every verdict
the committed protocol names (``uarl.analysis.edition.answer``), which carries the exploratory interpolation
lines inside it.
"""

from __future__ import annotations

from pathlib import Path

from uarl import artifacts

FILE = "answer.md"
PROTOCOLS = ("exploratory", "registered")


def exploratory_text(lines: str) -> str:
    """The exploratory answer's lines as ``answer.md``."""
    return ("# The study's answer (written by notebooks/07_results.py)\n\n"
            + "\n".join(f"- {line}" for line in lines.splitlines()) + "\n")


def write(directory: str | Path, protocol: str, exploratory: str, registered: str | None = None) -> str:
    """Write ``answer.md`` in ``directory`` for ``protocol``; returns its text. A registered protocol needs its
    answer (``registered``); an exploratory one has none."""
    if protocol not in PROTOCOLS:
        raise ValueError(f"results.protocol={protocol!r}: allowed {list(PROTOCOLS)}")
    if (protocol == "registered") != (registered is not None):
        raise ValueError(f"results.protocol={protocol!r}: the registered answer is given exactly when the protocol is "
                         f"registered (got {'one' if registered is not None else 'none'})")
    text = registered if protocol == "registered" else exploratory_text(exploratory)
    with artifacts.atomic_path(Path(directory) / FILE) as tmp:
        tmp.write_text(text)
    return text
