"""The `climbot` command line.  Parsing and printing only; the work is done in the library.

One module per command (`climbot/cli/<command>.py`, each with `add_parser(sub)` and
`run(args)`); what they share is in `climbot.cli.common`."""

from __future__ import annotations

import argparse
import sys

from climbot.cli import (baseline, config, design, manipulate, model, optimise, pareto, plan,
                         report, sweep, track, verify)
from climbot.runtime import interrupts
from climbot.runtime.errors import InputError
from climbot.runtime.progress import bar_wanted, configure_logging, enable_bar

COMMANDS = (config, model, baseline, optimise, plan, track, pareto, design, manipulate, sweep,
            verify, report)
"""The command modules, in the order of `climbot --help`."""


ALIASES = {"engine": "plant_engine", "minimise": "objective"}
"""Library option names whose flag has another name (the others' flags are --NAME)."""


def _action_of(option: str, subparser: argparse.ArgumentParser):
    dest = ALIASES.get(option, option)
    for action in subparser._actions:
        if action.dest == dest and action.option_strings:
            return action
    return None


def flag_of(option: str, subparser: argparse.ArgumentParser) -> str | None:
    """The flag of the command that sets the library's `option`, or None."""
    action = _action_of(option, subparser)
    return None if action is None else max(action.option_strings, key=len)


def shown(exc: InputError, subparser: argparse.ArgumentParser) -> str:
    """An InputError's message as the command line says it: `option = value` becomes
    `--flag value` for each option the error names that the command has a flag for (and
    `option = True` of a switch becomes `--flag`)."""
    text = str(exc)
    options = exc.option if isinstance(exc.option, tuple) else (exc.option,)
    for option in filter(None, options):
        action = _action_of(option, subparser)
        if action is None:
            continue
        flag = max(action.option_strings, key=len)
        if action.nargs == 0:
            text = text.replace(f"{option} = True", flag)
        text = text.replace(f"{option} = ", f"{flag} ", 1)
    return text


class _Parser(argparse.ArgumentParser):
    """argparse with climbot's one-line errors (usage is in --help), exit 2."""

    def error(self, message):
        if "expected one argument" in message:
            message += " (a value that starts with '-' is written --flag=VALUE)"
        self.exit(2, f"{self.prog}: error: {message}; see `{self.prog} --help`\n")


class _Once(argparse._StoreAction):
    """A flag that takes one value and may be given once: a second value is refused,
    not silently taken over the first."""

    def __call__(self, parser, namespace, values, option_string=None):
        given = namespace.__dict__.setdefault("_given", {})
        if self.dest in given:
            parser.error(f"{option_string} given twice ({given[self.dest]} and {values}); "
                         f"give it once")
        given[self.dest] = values
        super().__call__(parser, namespace, values, option_string)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="climbot", description="Design, optimal control and simulation of a truss climber.")
    sub = parser.add_subparsers(dest="command", required=True)
    for command in COMMANDS:
        command.add_parser(sub)
    for subparser in sub.choices.values():
        for action in subparser._actions:
            if type(action) is argparse._StoreAction and action.option_strings:
                action.__class__ = _Once
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    args.__dict__.pop("_given", None)
    configure_logging(args.verbosity)
    enable_bar(bar_wanted(args.__dict__.pop("progress", False), args.verbosity))
    interrupts.install()
    try:
        return _run(args, parser)
    finally:
        enable_bar(False)


def _run(args, parser) -> int:
    try:
        code = _on_pool(args)
    except InputError as exc:  # only the project's own: anything else is a bug, with traceback
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        print(f"climbot {args.command}: error: {shown(exc, sub.choices[args.command])}",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return _interrupted(args.command)
    except Exception as exc:
        if not interrupts.requested():
            raise
        # CasADi swallows a KeyboardInterrupt raised inside its own calls and fails
        # them instead: after a Ctrl-C, such a failure is the interrupt's doing
        print(f"climbot {args.command}: stopped in the middle of a call "
              f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})",
              file=sys.stderr)
        return _interrupted(args.command)
    if interrupts.requested() and code != 0:  # a run that gave up because it was stopped
        return _interrupted(args.command)
    return code


def _on_pool(args) -> int:
    """The command, on the Dask cluster its --scheduler names (connected before any
    work), else on the local pool."""
    address = args.__dict__.pop("pool_scheduler", None)
    if not address:
        return args.run(args)
    from climbot.runtime.pool import connect, on_dask
    client = connect(address)
    with client, on_dask(client):
        return args.run(args)


def _interrupted(command: str) -> int:
    print(f"\nclimbot {command}: interrupted; what had finished is on disk, and the same "
          f"command resumes", file=sys.stderr)
    return 130


if __name__ == "__main__":
    raise SystemExit(main())
