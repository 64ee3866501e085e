"""How much of the project one command goes through: a trace (``sys.setprofile``) of a command run in this process,
counting the calls into the project's own functions (dmn_runtime, dmn_eval, dmn_export, dmn_bench), the distinct
functions and modules they reach, and the changes of module between one project call and the next.

    python -m dmn_bench.trace_calls [--list] dmn-infer dmn_runtime/samples/left.png dmn_runtime/samples/right.png \
        -o /tmp/d.pfm

A module's and a class's top level (their import) are not counted, nor what a module's top level calls (once, at its
import), nor comprehensions and generator expressions (part of the function they are written in). The figure is the
one issue 23 sizes the runtime by: a command that checks each value once reaches few functions.
"""
from __future__ import annotations

import inspect
import sys
from collections import Counter
from dataclasses import dataclass, field
from importlib import import_module, metadata
from pathlib import Path
from typing import Callable

import click

from dmn_runtime.cli.common import OneLineUsageCommand, reports_errors

PACKAGES = ("dmn_runtime", "dmn_eval", "dmn_export", "dmn_bench")
TOOL = "dmn_bench.trace_calls"  # this module, whatever name it runs under: not counted
# Code objects that are part of the function they are written in, not functions of their own (Python 3.12 inlines
# the comprehensions): counted as that function's body. A module's and a class's body (their import) are no
# function either (not CO_OPTIMIZED).
_PARTS = ("<genexpr>", "<listcomp>", "<dictcomp>", "<setcomp>")


@dataclass(kw_only=True)
class Trace:
    """The project calls of one traced run: each distinct (module, function) with its count, in first-call order,
    and the number of times consecutive project calls were in different modules."""
    calls: Counter = field(default_factory=Counter)
    module_changes: int = 0
    exit_code: int | None = None

    @property
    def functions(self) -> int:
        return len(self.calls)

    @property
    def modules(self) -> int:
        return len({module for module, _ in self.calls})

    def line(self) -> str:
        return (f"{sum(self.calls.values())} calls into {self.functions} distinct project functions in "
                f"{self.modules} modules, {self.module_changes} changes of module")


def _package_roots() -> dict[str, str]:
    """Each project package's folder (as code objects name their files) -> its import name."""
    return {str(Path(import_module(name).__file__).parent) + "/": name for name in PACKAGES}


def _module_of(filename: str, roots: dict[str, str]) -> str | None:
    """A code object's file -> its project module ('dmn_runtime.running.plan'), or None outside the project."""
    for root, package in roots.items():
        if filename.startswith(root):
            parts = filename[len(root):].removesuffix(".py").split("/")
            return ".".join([package, *[part for part in parts if part != "__init__"]])
    return None


def trace(command: Callable[[], object]) -> Trace:
    """Run ``command()`` (a SystemExit is its exit code) under the tracer -> Trace."""
    roots, result, last = _package_roots(), Trace(), [None]
    modules: dict[str, str | None] = {}

    def profile(frame, event, arg) -> None:
        if event != "call":
            return
        code = frame.f_code
        if code.co_filename not in modules:
            modules[code.co_filename] = _module_of(code.co_filename, roots)
        module = modules[code.co_filename]
        if (module is None or module == TOOL or not code.co_flags & inspect.CO_OPTIMIZED or code.co_name in _PARTS
                or frame.f_back is not None and frame.f_back.f_code.co_name == "<module>"):
            return
        result.calls[(module, code.co_qualname)] += 1
        if last[0] is not None and last[0] != module:
            result.module_changes += 1
        last[0] = module

    sys.setprofile(profile)
    try:
        command()
    except SystemExit as done:
        result.exit_code = done.code if isinstance(done.code, int) else 1
    finally:
        sys.setprofile(None)
    return result


def project_scripts() -> dict[str, metadata.EntryPoint]:
    """This project's console scripts ('dmn-infer', ...) -> their entry points."""
    return {entry.name: entry for entry in metadata.entry_points(group="console_scripts")
            if entry.value.split(".")[0].split(":")[0] in PACKAGES}


@click.command(cls=OneLineUsageCommand, context_settings={"help_option_names": ["-h", "--help"], "allow_interspersed_args": False})
@click.option("--list", "listing", is_flag=True, help="Also print every function reached, with its count.")
@click.argument("script")
@click.argument("args", nargs=-1, type=click.UNPROCESSED)
@reports_errors
def main(listing: bool, script: str, args: tuple[str, ...]) -> None:
    """Trace SCRIPT (one of this project's commands: dmn-infer, dmn-bench, ...) run with ARGS in this process, and
    print how many calls into the project's functions it makes, in how many functions and modules, with how many
    changes of module."""
    scripts = project_scripts()
    if script not in scripts:
        raise click.BadParameter(f"{script!r} is not one of this project's commands ({', '.join(sorted(scripts))})",
                                 param_hint="'SCRIPT'")
    command = scripts[script].load()
    found = trace(lambda: command.main(list(args), prog_name=script))
    if listing:
        for (module, function), count in found.calls.items():
            click.echo(f"{count:4d}  {module}.{function}")
    click.echo(f"{script}: exit {found.exit_code}; {found.line()}")


if __name__ == "__main__":
    main()
