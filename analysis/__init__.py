"""Statistics, tables and figures regenerated from a study's MCAP logs.

`analyze(study_dir, out_dir)` reads only the trial logs and questionnaire answers in `study_dir`
and writes, under `out_dir`:

- `trials.csv`, `likert.csv`, `tests.csv`, `exclusions.csv`, `key_findings.csv` (the paper's
  headline numbers next to this study's), `checks.csv` (issue 5's acceptance checks, met or not),
  `summary_completion_time.csv`, `summary_likert.csv` and (ablation data) `summary_ablation.csv`,
  each with a JSON codebook beside it;
- `report.md` (the paper's tables, the tests, exclusions, methods and library versions);
- `tables/*.tex` and `figures/*.png` (Fig. 4 completion times, Fig. 5 Likert medians, Fig. 3
  ablation curves when the directory holds ablation data).
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

import pandas as pd

from ilsa.exceptions import DataError

if TYPE_CHECKING:
    from analysis.load import LoadedStudy
    from analysis.results import StudyResults

__all__ = ["AnalysisResult", "analyze", "analyze_frames"]


@dataclass
class AnalysisResult:
    """What `analyze` computed and wrote."""

    out_dir: Path
    loaded: LoadedStudy
    results: StudyResults
    files: dict[str, Path] = field(default_factory=dict)  # key -> written path

    @property
    def trials(self) -> pd.DataFrame:
        return self.loaded.trials

    @property
    def likert(self) -> pd.DataFrame:
        return self.loaded.likert

    @property
    def tests(self) -> pd.DataFrame:
        return self.results.tests

    @property
    def exclusions(self) -> list:
        return self.loaded.exclusions

    def summary_text(self) -> str:
        """The key tables as Markdown, for printing (the demo): completion time per trial, the
        paper's numbers next to this study's, and the acceptance checks."""
        from analysis import report, tables

        res = self.results
        parts = []
        if len(res.time_descriptives):
            parts += ["Completion time [s], mean ± SD:", tables.to_markdown(tables.completion_time_table(res.time_descriptives))]
        if len(res.ablation_descriptives):
            parts += ["Ablation completion time [s], mean ± SD:", tables.to_markdown(tables.ablation_table(res.ablation_descriptives, res.ablation_reductions))]
        kf = res.key_findings
        if kf is not None and len(kf):
            shown = report.computed_findings(kf)
            parts += ["This study next to the paper:", tables.to_markdown(shown)]
        if res.checks is not None and len(res.checks):
            parts += ["Acceptance checks (issue 5):", tables.to_markdown(res.checks)]
        parts.append(f"Files: {self.out_dir} (report.md, trials.csv, likert.csv, tests.csv, tables/, figures/)")
        return "\n".join(parts)


def analyze(
    study_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    jobs: int | None = None,
    log: TextIO | None = sys.stderr,
    ablation_reference: str | None = None,
) -> AnalysisResult:
    """Analyse the study in `study_dir` into `out_dir` (created if needed).

    jobs: worker processes for reading logs (default 1: the indexed read is ~2 ms per file).
    log: where exclusions and recovered files are reported, one line each (None: nowhere; they are
    in the report and `exclusions.csv` regardless).
    ablation_reference: the ablation variant the others are tested against; None: ilsa, on the
    tasks that have it. A name given is checked: a DataError unless every task of the ablation has
    trials of it from trial 2 on (also when the logs hold no ablation at all).
    Raises DataError when the directory is missing, holds no trial log or no usable one (the
    exclusions are printed first), or when `out_dir` is an existing file; a ConfigError when it
    cannot be made or written (both checked before the logs are read).
    """
    from analysis.load import load_study

    check_out_dir(out_dir)  # before the logs are read: a refusal after minutes of reading helps nobody
    loaded = load_study(study_dir, jobs=jobs)
    if log is not None:
        for e in loaded.exclusions:  # "missing: ..." reasons are printed under that word, not "excluded"
            if e.reason.startswith("missing: "):
                print(f"missing: {e.path}: {e.reason[len('missing: '):]}", file=log)
            else:
                print(f"excluded: {e.path}: {e.reason}", file=log)
        for p in loaded.recovered:
            print(f"recovered: {p} (footer/index lost or damaged, read by a scan; included)", file=log)
    if loaded.trials.empty:
        raise DataError(f"none of the {loaded.n_files} trial logs under {str(study_dir)!r} could be used (every one excluded; reasons listed above)")
    return analyze_frames(loaded, out_dir, study_label=str(study_dir), ablation_reference=ablation_reference)


def check_out_dir(out_dir: str | os.PathLike) -> None:
    """Refuse an output folder that cannot be made or written, before any work: a DataError when it
    is a file, a ConfigError (`study.paths.check_output_dir`) when a file stands on its path or the
    folder (or the nearest existing one above it) does not take a new file."""
    from study.paths import check_output_dir

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise DataError(f"output path {str(out)!r} is a file; give a directory")
    check_output_dir(out, "output folder")


def _check_reference(trials: pd.DataFrame, reference: str) -> None:
    """A DataError (one line) unless every task of the ablation has trials of `reference` from
    trial 2 on, where its paired tests begin."""
    from analysis.results import ABLATION_FIRST_LATE_TRIAL

    abl = trials.loc[trials["study_kind"] == "ablation"]
    if abl.empty:
        raise DataError(f"--reference {reference!r}: these logs hold no ablation trials to test")
    variants = ", ".join(sorted(set(abl["variant"].dropna())))
    late = abl.loc[abl["trial"] >= ABLATION_FIRST_LATE_TRIAL]
    lacking = [t for t in sorted(abl["task"].unique()) if not (late.loc[late["task"] == t, "variant"] == reference).any()]
    if lacking:
        raise DataError(f"reference variant {reference!r} has no ablation trials from trial {ABLATION_FIRST_LATE_TRIAL} "
                        f"on for task {', '.join(lacking)}; variants: {variants}")


def analyze_frames(loaded: LoadedStudy, out_dir: str | os.PathLike, *, study_label: str = "study",
                   ablation_reference: str | None = None) -> AnalysisResult:
    """Compute and write every output from an already loaded study (`analysis.load.LoadedStudy`)."""
    from analysis import codebook, figures, report, tables
    from analysis.results import compute_results

    out = Path(out_dir)
    check_out_dir(out)
    if ablation_reference is not None:  # checked before anything is written
        _check_reference(loaded.trials, ablation_reference)
    # only in a folder an analysis wrote to are the optional names the analysis' own: one with a report,
    # or with the trials table and its codebook (an earlier run stopped before its report)
    analysed_before = (out / "report.md").is_file() or all((out / f).is_file() for f in ANALYSIS_MARKERS)
    if analysed_before:  # an earlier report must never sit beside this run's tables if this run stops part-way
        (out / "report.md").unlink(missing_ok=True)
    (out / "tables").mkdir(parents=True, exist_ok=True)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    res = compute_results(loaded.trials, loaded.likert, ablation_reference or "ilsa")
    files: dict[str, Path] = {}


    def write(frame: pd.DataFrame, path: Path, book: dict[str, dict]) -> tuple[Path, Path]:
        # a protocol's own variants, described from their logs, join every codebook with a variant column
        return codebook.write_csv_with_sidecar(frame, path, codebook.with_variant_levels(book, loaded.variant_descriptions))

    files["trials"], files["trials_codebook"] = write(loaded.trials, out / "trials.csv", codebook.TRIALS_CODEBOOK)
    files["likert"], files["likert_codebook"] = write(loaded.likert, out / "likert.csv", codebook.LIKERT_CODEBOOK)
    files["tests"], files["tests_codebook"] = write(res.tests, out / "tests.csv", codebook.TESTS_CODEBOOK)
    files["key_findings"], files["key_findings_codebook"] = write(res.key_findings, out / "key_findings.csv", codebook.KEY_FINDINGS_CODEBOOK)
    files["checks"], _ = write(res.checks, out / "checks.csv", codebook.CHECKS_CODEBOOK)
    files["summary_completion_time"], _ = write(res.time_descriptives, out / "summary_completion_time.csv", codebook.TIME_SUMMARY_CODEBOOK)
    files["summary_likert"], _ = write(res.likert_summary, out / "summary_likert.csv", codebook.LIKERT_SUMMARY_CODEBOOK)
    if len(res.ablation_descriptives):
        files["summary_ablation"], _ = write(res.ablation_descriptives, out / "summary_ablation.csv", codebook.TIME_SUMMARY_CODEBOOK)
    excl = pd.DataFrame([{"file": e.path, "reason": e.reason} for e in loaded.exclusions], columns=["file", "reason"])
    files["exclusions"], files["exclusions_codebook"] = write(
        excl, out / "exclusions.csv",
        {"file": {"Description": "file (relative to the study directory) or 'questionnaire'"}, "reason": {"Description": "why it was left out"}},
    )

    tex_specs = {
        "completion_times": (tables.completion_time_table(res.time_descriptives), "Completion time [s], mean $\\pm$ SD per trial", "tab:completion-times"),
        "reductions": (tables.reduction_table(res.reductions), "Reduction of the mean completion time from the first to the last trial", "tab:reductions"),
        "differences": (tables.difference_table(res.differences), "ILSA vs teleoperation, mean over all trials (G1)", "tab:differences"),
        "tests": (tables.tests_table(res.tests), "Statistical tests (two-sided)", "tab:tests"),
        "likert": (tables.likert_table(res.likert_summary), "Likert responses after the last trial, median [Q1, Q3]", "tab:likert"),
    }
    if len(res.ablation_descriptives):
        tex_specs["ablation"] = (tables.ablation_table(res.ablation_descriptives, res.ablation_reductions), "Ablation: completion time [s], mean $\\pm$ SD per trial", "tab:ablation")
    tex_rel: dict[str, str] = {}
    for key, (frame, caption, label) in tex_specs.items():
        if not len(frame):  # no data for it (a user study's tables for an ablation): no empty table
            continue
        p = out / "tables" / f"{key}.tex"
        text = tables.to_latex(frame, caption=caption, label=label, caption_is_latex=True)
        p.write_text(text, encoding="utf-8")
        files[f"tex_{key}"] = p
        tex_rel[key] = str(p.relative_to(out))

    fig_rel: dict[str, str] = {}
    user_desc = res.time_descriptives
    if len(user_desc):
        files["fig4"] = figures.fig4_completion_times(user_desc, out / "figures" / "fig4_completion_times.png")
        fig_rel["fig4"] = str(files["fig4"].relative_to(out))
    if len(res.likert_summary):
        files["fig5"] = figures.fig5_likert_medians(res.likert_summary, out / "figures" / "fig5_likert_medians.png")
        fig_rel["fig5"] = str(files["fig5"].relative_to(out))
    if len(res.ablation_descriptives):
        files["fig3"] = figures.fig3_ablation(res.ablation_descriptives, out / "figures" / "fig3_ablation.png")
        fig_rel["fig3"] = str(files["fig3"].relative_to(out))

    text = report.build_report(loaded, res, study_label, fig_rel, tex_rel)
    files["report"] = report.write_report(text, out / "report.md")
    if analysed_before:
        _remove_stale_outputs(out, files.values())
    return AnalysisResult(out_dir=out, loaded=loaded, results=res, files=files)


ANALYSIS_MARKERS = ("trials.csv", "trials.json")
"""Outputs every analysis writes first; with report.md they mark a folder as an earlier analysis'."""

OPTIONAL_OUTPUTS = ("summary_ablation.csv", "figures/fig3_ablation.png", "figures/fig4_completion_times.png",
                    "figures/fig5_likert_medians.png",
                    *(f"tables/{t}.tex" for t in ("ablation", "completion_times", "reductions", "differences", "tests",
                                                  "likert")))
"""Outputs written only when the logs hold the data for them (ablation trials, user-study trials,
Likert answers, tests), relative to the output directory; a CSV's codebook goes with it."""


def _remove_stale_outputs(out: Path, written: object) -> None:
    """Remove what an earlier analysis into the same directory (one with a report.md, or with
    ANALYSIS_MARKERS) wrote and this one did not (an ablation's figure beside a user study's
    report). Only these names, and only files, are touched."""
    from analysis.codebook import sidecar_path

    keep = {Path(p).resolve() for p in written}  # type: ignore[attr-defined]
    for rel in OPTIONAL_OUTPUTS:
        p = out / rel
        if p.resolve() not in keep:
            for q in (p, sidecar_path(p)) if p.suffix == ".csv" else (p,):
                if q.is_file():
                    q.unlink()
