"""``ctem report``: an offline HTML report of collections, datasets, benchmarks and terrain properties.

Layers: reads what the stages wrote (JSON reports, PNGs, recordings) through :mod:`ctem.io`; writes a static
folder of HTML, pictures and our own CSS/JS (``assets/``). See :mod:`ctem.report.build`.
"""

from ctem.report.build import ReportParams, ReportResult, ReportSection, run_report
from ctem.report.discover import KINDS, Source, discover

__all__ = ["KINDS", "ReportParams", "ReportResult", "ReportSection", "Source", "discover", "run_report"]
