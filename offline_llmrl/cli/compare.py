"""``compare``: run folders compared, one loader for every view (pools, claims, screens,
targets, parity); ``offline_llmrl.experiments.compare`` does the work."""

from __future__ import annotations

import shlex
from pathlib import Path

import typer

from offline_llmrl.cli.app import app

compare_app = typer.Typer(no_args_is_help=True, help=(
    "Compare finished runs: two pools, the paper's claims, a grid's screens and targets, "
    "pre-registered parity. Every view reads the runs' eval.json and states its intervals."))
app.add_typer(compare_app, name="compare")

REPS_HELP = "bootstrap resamples per interval"


def _write(text: str, out: Path | None) -> None:
    if out is not None:
        out.write_text(text)
    typer.echo(text.rstrip("\n"))


@compare_app.command("pools")
def pools(
    x: str = typer.Argument(..., metavar="X", help="NAME=GRID:CELL[,GRID:CELL...]: the runs "
                            "of X, pooled from one or more grids (identical settings)"),
    y: str = typer.Argument(..., metavar="Y", help="NAME=GRID:CELL[,GRID:CELL...]: the runs of Y"),
    reps: int = typer.Option(2000, help=REPS_HELP),
):
    """X - Y between two pools of runs: the return IQM, the collision rate, the success rate
    (scenarios with a goal) and lane changes."""
    from offline_llmrl.experiments.compare import load_pool, pool_rows

    typer.echo("\n".join(pool_rows(load_pool(x), load_pool(y), reps)))


@compare_app.command("targets")
def targets(
    x: str = typer.Argument(..., metavar="X", help="NAME=GRID:CELL[,GRID:CELL...]: the agent"),
    env: str = typer.Option(..., "--env", help="NAME=GRID:CELL[,...]: the env DQN, the baseline"),
    ppo: str = typer.Option(None, "--ppo", help="NAME=GRID:CELL[,...]: the env PPO"),
    file: Path = typer.Option(None, "--targets", help="a targets YAML (default: the shipped "
                              "configs/targets.yml; configs/targets-scenarios.yml for the "
                              "scenarios)"),
    reps: int = typer.Option(2000, help=REPS_HELP),
):
    """The targets of the defaults for one pool against its baselines, each on the point
    estimates and with the probability over the bootstrap that it holds."""
    from offline_llmrl.experiments.compare import load_pool, load_targets, target_rows

    base = {"env": load_pool(env), **({"ppo": load_pool(ppo)} if ppo else {})}
    typer.echo("\n".join(target_rows(load_pool(x), base, load_targets(file), reps)))


@compare_app.command("screens")
def screens(
    grid: Path = typer.Argument(..., help="an experiment folder (results/<grid> or a release)"),
    baselines: Path = typer.Option(None, "--baselines", help="the grid whose dqn-env and "
                                   "ppo-env (same training seeds) are the baselines"),
    out: Path = typer.Option(None, "--out", help="also write the table here (e.g. screens.md)"),
    reps: int = typer.Option(2000, help=REPS_HELP),
):
    """Every cell of a grid against its env DQN and PPO, with each target of the defaults."""
    from offline_llmrl.experiments.compare import screens_text

    _write(screens_text(grid, reps, baselines), out)


@compare_app.command("parity")
def parity(
    grid: Path = typer.Argument(..., help="an experiment folder whose grid pre-registers "
                                "equivalence: (e.g. results/sim)"),
    out: Path = typer.Option(None, "--out", help="also write the text here (e.g. parity.md)"),
    reps: int = typer.Option(2000, help=REPS_HELP),
):
    """The grid's pre-registered equivalence tests: each difference's interval inside its
    margin (two one-sided tests)."""
    from offline_llmrl.experiments.compare import parity_text

    text, _ = parity_text(grid, reps)
    _write(text, out)


@compare_app.command("claims")
def claims(
    rq1: Path = typer.Option(..., "--rq1", help="the grid of RQ1 (dqn-env, ppo-env, dqn-llm, "
                             "ppo-llm), e.g. results/reported/defaults"),
    rq2: Path = typer.Option(None, "--rq2", help="the grid of RQ2, e.g. results/reported/rq2-10"),
    rq3: Path = typer.Option(None, "--rq3", help="the grid of RQ3, e.g. results/reported/rq3-10"),
    headline: Path = typer.Option(None, "--headline", help="the pre-registered headline grid "
                                  "(RQ1's DQN claims on its seeds, first), e.g. "
                                  "results/reported/headline"),
    out: Path = typer.Option(None, "--out", help="write CLAIMS.md here"),
    reps: int = typer.Option(2000, help=REPS_HELP),
):
    """The paper's claims, point by point, with a Holm-adjusted verdict beside each."""
    from offline_llmrl.experiments.compare import claims_text

    given = [("--headline", headline), ("--rq1", rq1), ("--rq2", rq2), ("--rq3", rq3),
             ("--reps", None if reps == 2000 else reps)]
    command = "offline-llmrl compare claims " + " ".join(
        f"{flag} {shlex.quote(str(v))}" for flag, v in given if v is not None)
    _write(claims_text(rq1, rq2, rq3, reps, command, Path.cwd(), headline), out)
