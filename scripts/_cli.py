"""Shared bits of the command lines: one-line errors, progress bars, torch threads, the task and
DQN flags of the pipeline scripts, and the campaign commands generated from their config
dataclasses (:func:`campaign_main`)."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from tqdm import tqdm

from abstraction.compute import set_threads  # noqa: F401  (the CLIs set threads through here)
from sim.errors import PucksError


class CLIExit(SystemExit):
    """Raised by :func:`cli_errors` after printing the one-line message."""


@contextlib.contextmanager
def cli_errors() -> Iterator[None]:
    """Turn the project's errors (:class:`~sim.errors.PucksError`; programming errors keep their
    traceback) into ``error: <message>`` on stderr and exit status 2."""
    try:
        yield
    except (PucksError, FileNotFoundError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"error: {type(exc).__name__}: {msg}", file=sys.stderr)
        raise CLIExit(2) from None
    except KeyboardInterrupt:
        print("interrupted; every output is written atomically, none is half-written", file=sys.stderr)
        raise CLIExit(130) from None


def progress_bar(total: int, desc: str, enabled: bool = True) -> Any:
    """A tqdm bar on stderr (disabled: a bar that draws nothing)."""
    return tqdm(total=total, desc=desc, disable=not enabled, leave=False, dynamic_ncols=True)


def add_common(p: Any, out_default: str) -> None:
    """--seed, --tiny, --out, --rerun, --threads, --no-progress, --precision."""
    from pathlib import Path

    p.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    p.add_argument("--tiny", action="store_true", help="seconds-long configuration (tests)")
    p.add_argument("--out", type=Path, default=Path(out_default), help=f"output folder (default {out_default})")
    p.add_argument("--rerun", type=Path, default=None, metavar="PATH", help="write a rerun .rrd recording")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    add_precision(p)


def add_precision(p: Any, default: str | None = "auto") -> None:
    """--precision of every network the command trains or evaluates."""
    from abstraction.compute import PRECISIONS

    p.add_argument("--precision", choices=list(PRECISIONS), default=default,
                   help="network forward passes: auto (bf16 where the CPU/GPU has bf16 matrix units), "
                        "fp32 or bf16 (default auto)")


def add_dqn_options(p: Any) -> None:
    """The DQN knobs a CPU-sized run may want to change; each defaults to the config's value."""
    p.add_argument("--train-frequency", type=int, default=None, help="env steps per DQN update (default 1)")
    p.add_argument("--exploration-steps", type=int, default=None,
                   help="steps over which the DQN's epsilon falls to 0.1 (default: the thesis's)")
    from abstraction.optim import OPTIMIZERS

    p.add_argument("--optimizer", choices=list(OPTIMIZERS), default=None,
                   help="DQN optimiser (default sgd: momentum SGD, the thesis's; adam learns faster in short runs)")
    p.add_argument("--learning-rate", type=float, default=None, help="DQN learning rate (default 1e-4)")


def with_dqn_options(dqn: Any, args: Any) -> Any:
    """``dqn`` (a DQNConfig) with the options of :func:`add_dqn_options` that were given."""
    import dataclasses

    from experiments.pipeline import PipelineError

    changes = {k: getattr(args, k) for k in ("train_frequency", "exploration_steps", "optimizer", "learning_rate",
                                             "precision")
               if getattr(args, k, None) is not None}
    try:
        return dataclasses.replace(dqn, **changes)
    except ValueError as exc:
        raise PipelineError(f"bad DQN option: {exc}") from None


def add_task(p: Any, prefix: str = "", required: bool = True) -> None:
    """--{prefix}task and --{prefix}num-pucks (:func:`add_geometry` adds --grid-size / --resolution)."""
    from envs.task_table import task_entries

    dash = f"{prefix}-" if prefix else ""
    aliases = ", ".join(e.alias for e in task_entries())  # from the task registry, never a copy
    p.add_argument(f"--{dash}task", required=required, default=None,
                   help=f"env id (pucks/GridStack-v0, ...) or alias ({aliases})")
    p.add_argument(f"--{dash}num-pucks", type=int, default=None, help="pucks (default: the task's)")


def add_geometry(p: Any) -> None:
    """--grid-size and --resolution, shared by a command's source and target tasks."""
    p.add_argument("--grid-size", type=int, default=None, help="C of a C x C grid task")
    p.add_argument("--resolution", type=int, default=None, help="height-map side of a pixel task")


def task_spec(task: str, num_pucks: int | None, grid_size: int | None, resolution: int | None) -> Any:
    from envs.task_table import TaskSpec

    return TaskSpec(task, num_pucks=num_pucks, grid_size=grid_size, resolution=resolution)


@dataclasses.dataclass
class CampaignRequest:
    """A campaign command line, parsed: the config and where its outputs go."""

    config: Any
    """The campaign config (checked)."""
    out: Path
    """The campaign folder (ledger, caches, the run's JSON and PNG)."""
    stems: list[Path]
    """Where the JSON / PNG pair is written: ``out/NAME`` and, with --publish, the published one."""
    progress: bool
    """Draw a progress bar."""
    command: str
    """The command line, for the record."""


def campaign_cli(config_cls: Any, argv: list[str] | None, *, prog: str, description: str, out_default: str,
                 presets: dict[str, Any], output_name: Any, legacy_flags: dict[str, str] | None = None) -> CampaignRequest:
    """Parse a campaign command line: the config's flags are generated from its dataclass
    (tyro: each field's docstring is its help, its default the preset's value), on top of the
    preset ``--preset NAME`` (or ``--tiny`` / ``--full``) picks from ``presets`` (``reported``
    when none is given), plus the output flags every campaign has.

    Comma-separated lists (``--rows a,b``) are accepted beside tyro's space-separated ones, and
    ``legacy_flags`` maps the flags of earlier versions to the fields' (``--trials`` ->
    ``--seeds``). ``output_name(config)`` names the JSON / PNG pair.
    """
    import tyro

    from experiments.campaign import deferred_checks

    argv = list(sys.argv[1:] if argv is None else argv)
    command = f"python -m {prog} " + " ".join(argv)
    argv = _expand(argv, legacy_flags or {})
    p = argparse.ArgumentParser(prog=f"python -m {prog}", add_help=False)
    p.add_argument("--preset", choices=sorted(presets), default=None)
    p.add_argument("--tiny", action="store_const", const="tiny", dest="preset")
    p.add_argument("--full", action="store_const", const="full", dest="preset")
    p.add_argument("--out", type=Path, default=Path(out_default))
    p.add_argument("--publish", default=None)
    p.add_argument("--publish-dir", type=Path, default=None)
    p.add_argument("--no-progress", action="store_true")
    known, rest = p.parse_known_args(argv)
    name = known.preset or "reported"
    usage = (f"{description}\n\ncampaign options (besides the config's, below):\n"
             f"  --preset {{{','.join(sorted(presets))}}}  the defaults to start from (default reported;"
             f" --tiny and --full are shorthands)\n"
             f"  --out DIR        campaign folder: ledger, caches, results (default {out_default})\n"
             f"  --publish NAME   also write benchmarks/results/NAME.json and .png, and .md where the\n"
             f"                   experiment has per-record tables (the reported run; a --tiny run\n"
             f"                   only with --publish-dir DIR)\n"
             f"  --no-progress    hide the progress bar\n"
             + "".join(f"  {old:<16} the same as {new}\n" for old, new in (legacy_flags or {}).items()))
    with cli_errors():
        with deferred_checks():
            preset = presets[name]()
            config = tyro.cli(config_cls, args=rest, default=preset, prog=f"python -m {prog}",
                              description=usage)
        config.check()
    stems = [known.out / output_name(config)]
    # A tiny run is a smoke test: it publishes only where told to, never over the reported results.
    if known.publish is not None and (known.publish_dir is not None or name != "tiny"):
        stems.append((known.publish_dir or Path("benchmarks/results")) / known.publish)
    return CampaignRequest(config, known.out, stems, not known.no_progress, command)


@contextlib.contextmanager
def record_progress(req: CampaignRequest, unit: str, total: int, already: int,
                    describe: Callable[[dict[str, Any]], str | None]) -> Iterator[Callable[[dict[str, Any]], None]]:
    """A progress bar over a campaign's ``total`` records (``already`` of them in the ledger);
    yields the ``on_record`` callback that advances it with ``describe(record)`` as its note
    (records it describes as None do not count)."""
    with progress_bar(total, unit, req.progress) as bar:
        bar.update(already)

        def on_record(record: dict[str, Any]) -> None:
            note = describe(record)
            if note is not None:
                bar.update(1)
                bar.set_postfix_str(note)
        yield on_record


def finish_campaign(req: CampaignRequest, lines: list[str], new: int, resumed: int, wall_s: float, unit: str,
                    markdown: bool = False) -> None:
    """What a campaign command prints at the end: ``lines`` (its results), then what it did."""
    for line in lines:
        print(line)
    written = ", .png and .md" if markdown else " and .png"
    print(f"{new} new {unit}, {resumed} resumed, {wall_s:.0f} s; wrote {req.stems[0].with_suffix('.json')}{written}")


def campaign_main(experiment: Any, argv: list[str] | None, *, prog: str | None = None,
                  description: str | None = None) -> Any:
    """Run an :class:`~experiments.campaign.experiment.Experiment` from a command line: parse
    (:func:`campaign_cli`), run it under a progress bar, publish its JSON and PNG at every output
    stem, print its lines. Returns its run's stats."""
    from experiments.report import publish

    req = campaign_request(experiment, argv, prog=prog, description=description)
    config = req.config
    with cli_errors():
        if getattr(config, "plan", False):
            return print_plan(experiment, config, req.out)
        with record_progress(req, experiment.unit, experiment.total(config), experiment.finished(config, req.out),
                             experiment.describe) as on_record:
            stats = experiment.run(config, req.out, on_record)
        doc, plot, lines = experiment.report(config, stats, req.command, req.out)
        markdown = None if experiment.markdown is None else experiment.markdown(doc)
        publish(req.stems, doc, plot, markdown)
        finish_campaign(req, lines, stats.new, stats.skipped, stats.wall_s, experiment.unit, markdown is not None)
        return stats


def campaign_request(experiment: Any, argv: list[str] | None, *, prog: str | None = None,
                     description: str | None = None) -> CampaignRequest:
    """Parse an :class:`~experiments.campaign.experiment.Experiment`'s command line
    (:func:`campaign_cli` with the experiment's presets and output name); runs nothing."""
    return campaign_cli(experiment.config, argv, prog=prog or f"scripts.campaign {experiment.name}",
                        description=description or experiment.description, out_default=experiment.out_default,
                        presets=dict(experiment.presets), output_name=experiment.output_name,
                        legacy_flags=dict(experiment.legacy_flags))


def print_plan(experiment: Any, config: Any, out: Path) -> Any:
    """``--plan``: print what the campaign in ``out`` has left; returns the plan."""
    from experiments.campaign import CampaignError

    if experiment.plan is None:
        raise CampaignError(f"the {experiment.name} driver has no --plan")
    plan = experiment.plan(config, out)
    print("\n".join(plan.lines()))
    return plan


def _expand(argv: list[str], legacy_flags: dict[str, str]) -> list[str]:
    """``--old=v`` / ``--old v`` as the new flag; comma-separated values as separate values."""
    out: list[str] = []
    for arg in argv:
        flag, eq, value = arg.partition("=")
        if flag in legacy_flags:
            arg = legacy_flags[flag] + eq + value
        if arg.startswith("--") and "=" in arg:
            flag, _, value = arg.partition("=")
            out.append(flag)
            arg = value
        if not arg.startswith("-") and "," in arg:
            out.extend(v for v in arg.split(",") if v)
        else:
            out.append(arg)
    return out
