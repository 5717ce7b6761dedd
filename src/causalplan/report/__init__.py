"""Reports from a results store: tables, the paper's figures, the headline comparison, an HTML page."""

from causalplan.report.build import ReportResult, build_report
from causalplan.report.stats import mean_ci, paired_bootstrap_ci, t_ppf, wilcoxon_signed_rank

__all__ = ["ReportResult", "build_report", "mean_ci", "paired_bootstrap_ci", "t_ppf", "wilcoxon_signed_rank"]
