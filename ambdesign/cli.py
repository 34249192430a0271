"""The ``amb`` command (typer).  Thin: load the recipe, resolve inputs, call the stage, report.

User errors (bad recipe, bad data, missing/stale/corrupt artefact) end with a one-paragraph
message on stderr and exit code 2; a failed gate exits 1: a design stage refusing its safety gate
(:class:`~ambdesign.errors.GateError`, nothing written) or a failed verify gate.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from enum import Enum
from typing import Optional

import typer

from . import console, pipeline
from .artefact import read_artefact
from .artefacts import VerifyArtefact, not_applicable
from .errors import AmbError, GateError
from .recipe import load_recipe
from .runtime import handle_termination, pin_blas_threads, safety_net

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="ambdesign: identify, stabilise, detect, invert, AFC and verify for AMB spindles.")


def _version(value: bool):
    if value:
        from . import __version__

        typer.echo(f"ambdesign {__version__}")
        raise typer.Exit()


@app.callback()
def _options(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                          help="Print the version and exit."),
             quiet_: bool = typer.Option(False, "--quiet", "-q", help="No progress lines, no library warnings."),
             verbose: bool = typer.Option(False, "--verbose", "-v", help="Library warnings in full.")):
    """ambdesign: identify, stabilise, detect, invert, AFC and verify for AMB spindles."""
    from . import console

    console.configure(0 if quiet_ else 2 if verbose else 1)

OutOpt = typer.Option(Path("artefacts"), "--out", help="Folder for artefacts and figures.")
ForceOpt = typer.Option(False, "--force", help="Re-run even when up to date; accept stale inputs.")


class Figures(str, Enum):
    on = "on"
    off = "off"


FiguresOpt = typer.Option(Figures.on, "--figures", case_sensitive=False,
                          help="Draw the stage's figures (on) or not (off: faster; the artefacts are the same, the "
                               "stage's earlier figures are removed and the report says 'figures not drawn').")


def _fail(exc: Exception, code: int | None = None):
    """One paragraph on stderr; exit 1 for a refused safety gate, 2 for any other user error."""
    if code is None:
        code = 1 if isinstance(exc, GateError) else 2
    typer.echo(f"amb: error: {exc}", err=True)
    raise typer.Exit(code)


def _stage(name: str, recipe: Path, out: Path, force: bool, figures: Figures = Figures.on):
    try:
        r = load_recipe(recipe)
        t0 = time.perf_counter()
        path, _ = pipeline.run_stage(pipeline.BY_NAME[name], r, recipe, out, force=force, quiet=console.quiet(),
                                     figures=figures == Figures.on)
        typer.echo(f"{name}: wrote {path} ({time.perf_counter() - t0:.1f} s)")
        return path
    except AmbError as exc:
        _fail(exc)


@app.command()
def check(recipe: Optional[Path] = typer.Argument(None, help="Recipe to validate."),
          explain: Optional[str] = typer.Option(None, "--explain", metavar="KEY",
                                                help="Document a recipe key (e.g. stabilise.sensitivity_gate_db, "
                                                     "plant[fe].fe.path, detect) instead of validating.")):
    """Validate a recipe, or (--explain KEY) say what a recipe key means: type, default, bounds, unit."""
    from .recipe import explain as explain_key

    try:
        if explain is not None:
            typer.echo(explain_key(explain))
            return
        if recipe is None:
            raise AmbError("amb check: give a RECIPE to validate, or --explain KEY")
        r = load_recipe(recipe, deep=True)
    except AmbError as exc:
        _fail(exc)
    typer.echo(f"{recipe}: valid recipe '{r.name}' (plant: {r.plant.source}, {len(r.verify.scenarios)} verify scenarios)")


def _stage_command(name: str):
    """``amb NAME RECIPE``: one stage, its help from its contract."""

    def command(recipe: Path, out: Path = OutOpt, force: bool = ForceOpt, figures: Figures = FiguresOpt):
        _stage(name, recipe, out, force, figures)

    command.__doc__ = pipeline.BY_NAME[name].help[0].upper() + pipeline.BY_NAME[name].help[1:] + \
        f": {pipeline.BY_NAME[name].filename}."
    return command


for _st in pipeline.STAGES:
    if _st.name != "verify":  # verify reports its gates and exits 1 on a failed one (below)
        app.command(_st.name)(_stage_command(_st.name))


@app.command()
def design(recipe: Path, out: Path = OutOpt, force: bool = ForceOpt, figures: Figures = FiguresOpt):
    """Every design stage in order (stabilise, then detect, invert and afc as they arrive)."""
    for name in pipeline.DESIGN_STAGES:
        _stage(name, recipe, out, force, figures)


@app.command()
def verify(recipe: Path, out: Path = OutOpt, force: bool = ForceOpt, figures: Figures = FiguresOpt):
    """Run the recipe's verify scenarios against the truth plant: verify.h5, verify.json."""
    from .stages import verify as st_verify

    path = _stage("verify", recipe, out, force, figures)
    _report_verify(st_verify, path)


def _report_verify(st_verify, path: Path):
    try:
        ok = st_verify.passed(path)
    except AmbError as exc:
        _fail(exc)
    if not ok:
        typer.echo(f"verify: a gate failed; see {path.with_suffix('.json')}", err=True)
        raise typer.Exit(1)
    n = int(VerifyArtefact.read(path).metrics.get("gates_total", 0))
    typer.echo(f"verify: all {n} gates passed" if n else "verify: the recipe lists no scenarios; nothing verified")


@app.command()
def run(recipe: Path, out: Path = OutOpt, force: bool = ForceOpt, figures: Figures = FiguresOpt):
    """Run every stage in order, skipping those whose artefact is up to date."""
    from .stages import verify as st_verify

    try:
        r = load_recipe(recipe)
        for st in pipeline.STAGES:
            t0 = time.perf_counter()
            if not console.quiet():
                typer.echo(f"{st.name}: running ...", err=True)
            path, ran = pipeline.run_stage(st, r, recipe, out, force=force, skip_if_current=True, quiet=console.quiet(),
                                           figures=figures == Figures.on)
            if ran:
                typer.echo(f"{st.name}: wrote {path} ({time.perf_counter() - t0:.1f} s)")
            else:
                typer.echo(f"{st.name}: up to date, skipped ({path})")
    except AmbError as exc:
        _fail(exc)
    _report_verify(st_verify, out / pipeline.BY_NAME["verify"].filename)


def _summary(path: Path) -> dict:
    art = read_artefact(path)
    a = art.attrs
    return {
        "path": str(path),
        "schema": art.schema,
        "schema_version": int(a["schema_version"]),
        "created_utc": a["created_utc"],
        "ambdesign_version": a.get("ambdesign_version"),
        "recipe_sha256": a["recipe_sha256"],
        "inputs": art.inputs,
        "libraries": json.loads(a.get("libraries", "{}")),
        "gates": json.loads(a.get("gates", "{}")),
        "metrics": art.metrics,
        "not_applicable": not_applicable(a),
        "systems": {k: {"states": s.A.shape[0], "inputs": s.input_names, "outputs": s.output_names, "dt": s.dt}
                    for k, s in art.systems.items()},
        "datasets": {k: list(v.shape) for k, v in art.data.items()},
    }


@app.command()
def report(folder: Path = typer.Argument(..., help="Folder of a run's artefacts (amb run --out)."),
           out: Optional[Path] = typer.Option(None, "--out", help="Default: FOLDER/report.html.")):
    """One self-contained HTML page of the run for a design review: verdict, gates, figures, provenance."""
    from .report.cli import report_command

    try:
        path = report_command(folder, out)
    except AmbError as exc:
        _fail(exc)
    typer.echo(f"report: wrote {path}")


@app.command()
def diff(a: Path, b: Path, as_json: bool = typer.Option(False, "--json", help="One JSON object on stdout."),
         as_html: bool = typer.Option(False, "--html", help="An HTML page in the report's style."),
         out: Optional[Path] = typer.Option(None, "--out", help="With --html: the page (default diff.html)."),
         rtol: float = typer.Option(1e-3, "--rtol", min=0.0, help="Relative change flagged.")):
    """Gates and metrics of two runs side by side; changes beyond rtol flagged."""
    from .report.cli import diff_command

    try:
        r = diff_command(a, b, "html" if as_html else "json" if as_json else "text", out, rtol)
    except AmbError as exc:
        _fail(exc)
    typer.echo(f"diff: wrote {r}" if isinstance(r, Path) else r, nl=not isinstance(r, str))


@app.command()
def deploy(folder: Path = typer.Argument(..., help="Folder of the design artefacts (stabilise, detect, invert, afc)."),
           out: Path = typer.Option(..., "--out", help="Folder for the generated C library."),
           precision: str = typer.Option("double", "--precision", help="double or single."),
           recipe: Path = typer.Option(None, "--recipe", help="Optional check: the recipe the artefacts were made "
                                       "from (its detect.decision notch keys must equal detect.h5's, every artefact "
                                       "must be current for it; exit 2 otherwise). The notches come from detect.h5.")):
    """Generate the whole runtime controller as a C99 library (amb_controller.h/.c, README, Makefile)."""
    from .deploy.cli import deploy_command

    try:
        path = deploy_command(folder, out, precision, recipe)
    except AmbError as exc:
        _fail(exc)
    typer.echo(f"deploy: wrote {path}")


@app.command()
def zoo(n: int = typer.Option(..., "--n", min=1, max=1000, help="Number of spindles."),
        seed: int = typer.Option(0, "--seed", min=0, help="Seed of the zoo (spindle i depends on seed and i only)."),
        out: Path = typer.Option(..., "--out", help="Folder for the recipes, FE rotors and parameter files.")):
    """Generate N spindles nobody tuned the chain to (FE rotors + recipes), each commissioned."""
    from .zoo import zoo_command

    try:
        paths = zoo_command(n, seed, out)
    except AmbError as exc:
        _fail(exc)
    typer.echo(f"zoo: wrote {len(paths)} recipes into {out}")


@app.command()
def commission(recipe: Path, out: Optional[Path] = typer.Option(
        None, "--out", help="Write the commissioned recipe here (default: in place).")):
    """Design the first, decentralised controller that levitates the rotor, from its FE plant, and
    write it as the recipe's experiment.controller."""
    from .zoo import commission_command

    try:
        path = commission_command(recipe, out)
    except AmbError as exc:
        _fail(exc)
    typer.echo(f"commission: wrote {path}")


def _fmt(v) -> str:
    """Numbers with 6 significant digits (not 17), lists element-wise; NaN (not applicable) as n/a."""
    if isinstance(v, float):
        return "n/a" if v != v else f"{v:.6g}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


@app.command()
def show(file: Path, as_json: bool = typer.Option(False, "--json", help="One JSON object on stdout.")):
    """Show an artefact's header, metrics, systems and datasets."""
    try:
        s = _summary(file)
    except AmbError as exc:
        _fail(exc)
    if as_json:
        from .export import jsonable

        typer.echo(json.dumps(jsonable(s), indent=2, allow_nan=False))
        return
    typer.echo(f"{s['path']}: {s['schema']} v{s['schema_version']}, created {s['created_utc']}")
    typer.echo(f"  recipe sha256 {s['recipe_sha256'][:16]}..., inputs {list(s['inputs'])}")
    if s["gates"]:
        typer.echo("  gates:")
        for k, g in s["gates"].items():
            typer.echo(f"    {'PASS' if g['passed'] else 'FAIL'} {k}: {_fmt(g['value'])} {g['op']} {_fmt(g['limit'])} {g['unit']}"
                       + (f"  ({g['meaning']})" if g.get("meaning") else ""))
    typer.echo("  metrics:")
    for k, v in s["metrics"].items():
        typer.echo(f"    {k}: {_fmt(v)}")
    for k in s["not_applicable"]:
        typer.echo(f"    {k}: n/a")
    typer.echo("  systems: " + ", ".join(f"{k} ({v['states']} states)" for k, v in s["systems"].items()))


@app.command()
def export(file: Path, format: str = typer.Option(..., "--format", help="mat, npz or json"),
           output: Optional[Path] = typer.Option(None, "--output", "-o")):
    """Export an artefact's systems, metrics and datasets to MATLAB, NumPy or JSON."""
    from .export import export_artefact

    try:
        path = export_artefact(file, format, output)
    except AmbError as exc:
        _fail(exc)
    typer.echo(f"export: wrote {path}")


@app.command("export-records")
def export_records_cmd(file: Path, out: Path = typer.Option(..., "--out", help="Folder for prbs, validation, sweep files."),
                       format: str = typer.Option("csv", "--format", help="csv or h5")):
    """Write a plant.h5's experiment records in the measured-data format (README), e.g. to
    re-import them with plant: {source: measured}."""
    from .bench.measured import export_records

    if format not in ("csv", "h5"):
        _fail(AmbError(f"--format: expected csv or h5, got '{format}'"))
    try:
        paths = export_records(file, out, format)
    except AmbError as exc:
        _fail(exc)
    typer.echo("export-records: wrote " + ", ".join(str(p) for p in paths))


@app.command("afc-table")
def afc_table(delays: str = typer.Option("1,3,10,20", "--delays", help="Comma-separated delays d."),
              tones: int = typer.Option(1, "--tones", min=1, help="Number of tones m (small-frequency approximation)."),
              as_json: bool = typer.Option(False, "--json")):
    """Table 5.1: the IAFC gain bounds from Theorem 4 (closed forms) next to the numerical
    root-locus values of eq. 5.50 (and the thesis's printed values)."""
    from .afc.theory import table

    try:
        ds = [int(x) for x in delays.split(",") if x.strip()]
        if not ds or min(ds) < 1:
            raise ValueError
    except ValueError:
        _fail(AmbError(f"--delays: expected positive integers separated by commas, got '{delays}'"))
    # the numerical roots take about 9 s at d = 60 and grow fast beyond (d = 100: minutes)
    if max(ds) > 60 or len(ds) > 20 or tones > 4:
        _fail(AmbError(f"--delays/--tones: at most 20 delays of at most 60 samples and at most 4 tones "
                       f"(the numerical root locus of (5.50) grows steeply with d * m); got d up to {max(ds)}, "
                       f"{len(ds)} delays, {tones} tones"))
    rows = table(ds, tones)
    if as_json:
        typer.echo(json.dumps(rows, indent=2))
        return
    typer.echo(f"Table 5.1 (m = {tones} tone{'s' if tones > 1 else ''}): closed form | numerical roots of (5.50)"
               + (" | thesis" if tones == 1 else ""))
    typer.echo(f"{'d':>3}  {'mu_max':>17}  {'mu_opt':>17}  {'|p_opt|':>17}")
    for r in rows:
        th = r.get("thesis")
        typer.echo(f"{r['d']:>3}  {r['mu_max']:.4f} | {r['mu_max_numeric']:.4f}  {r['mu_opt']:.4f} | "
                   f"{r['mu_opt_numeric']:.4f}  {r['p_opt']:.4f} | {r['p_opt_numeric']:.4f}"
                   + (f"   thesis {th['mu_max']:.3f} {th['mu_opt']:.3f} {th['p_opt']:.3f}" if th else ""))


def main():  # pragma: no cover
    """The console entry point: BLAS pinned to one thread, and any exception that is not the
    tool's own reported as an internal error (exit 3, traceback in a log file)."""
    handle_termination()
    pin_blas_threads()
    with safety_net():
        app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
