"""Stage 6 — report: the paper's §4 comparison table, figures (Figs. 9–17) and index.html.

::

    from rtdst.report import build_report
    build_report(Path("runs"), Path("report"))      # → report/index.html

``paper_values`` holds the paper's own peaks (§4.2), ``runs`` reads a campaign's run
directory, ``summary`` computes and writes the comparison, ``figures`` draws, ``html`` writes
the page and ``build`` joins them.
"""

from rtdst.report.build import build_report
from rtdst.report.paper_values import PAPER_CASES, PaperCase, paper_case
from rtdst.report.runs import CaseRun, load_runs
from rtdst.report.summary import CaseSummary, summarise

__all__ = [
    "PAPER_CASES",
    "CaseRun",
    "CaseSummary",
    "PaperCase",
    "build_report",
    "load_runs",
    "paper_case",
    "summarise",
]
