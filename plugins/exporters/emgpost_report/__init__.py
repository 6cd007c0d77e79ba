"""The ``report`` exporter: ``report.html``, one static page with matplotlib figures inline as SVG and the metrics.

Registering costs nothing: matplotlib and the page code (``emgpost_report.page``) are imported inside
``export``, so ``emgpost --help`` and every job without a report stay at the import floor.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from emgpost import hookimpl
from emgpost import options as face
from emgpost.types import ExporterCapabilities, ExportOption

if TYPE_CHECKING:  # annotations only
    from collections.abc import Callable

    from emgpost.contracts import Exporter
    from emgpost.trajectory import Trajectory


MAX_TITLE = 200  # characters of the page heading
FLAG_WORDS = ("true", "false", "yes", "no", "on", "off", "1", "0", "")  # the words page._flag takes for sensitivity


class ReportExporter:
    """``report.html``: the path in its tube coloured by σ, position per axis with the ± ρ band, speed/acceleration
    before and after, σ and ρ, the deviation as a share of ρ, margins, orientation, Tables II and III and the
    program certificates.

    Options: ``sensitivity`` (bool, default false): rerun the job's fit at ρ*/2 and 2ρ* for Table III's extra
    columns (two more fits). ``title``: the page heading (default: the input's name and the fit).
    """

    name = "report"
    capabilities = ExporterCapabilities(
        outputs=("report.html",),
        reads_job=True,
        options=(
            ExportOption("title", face.text(MAX_TITLE), "the page heading (default: the input's name and the fit)"),
            ExportOption(
                "sensitivity",
                face.any_of(face.flag(), face.choice(0, 1, *FLAG_WORDS)),
                "rerun the fit at rho*/2 and 2 rho* for Table III (default false)",
            ),
        ),
        description="static HTML report: figures (matplotlib, inline SVG) and Tables II/III",
    )

    def export(self, trajectory: Trajectory, out_dir: Path, options: Mapping[str, Any]) -> list[Path]:
        """Write report.html."""
        from emgpost_report import page  # matplotlib: only when a report is written

        return [page.write(trajectory, Path(out_dir) / "report.html", options)]


@hookimpl
def register_exporters(register: Callable[[Exporter], None]) -> None:
    """Register the report exporter."""
    register(ReportExporter())
