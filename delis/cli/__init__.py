"""The ``delis`` command line: a click group over the commands in this package.

Each module in ``delis/cli`` (but ``_common``) defines one click command named ``command``. Those modules
import only click and the standard library at top level, so ``delis --help`` starts fast;
numpy, torch, hdbscan and pykitti are imported inside the commands that use them.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys

import click

from .. import __version__
from ..errors import DelisError


@click.group(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(__version__, prog_name="delis")
def cli():
    """Find and name the objects in KITTI-format LiDAR scans.

    \b
    Examples:
      delis segment scans/000000.bin --out segs/
      delis run ../kitti/object/training --out preds/
      delis eval --gt ../kitti/object/training --pred preds/
    """


def _register() -> None:
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{__name__}.{info.name}")
        cli.add_command(mod.command)


_register()


#: warnings shown once per command: category name -> how many more came (a drive of 100 scans
#: from a sensor mounted higher says so once, not 100 times)
_ONCE = {"MountingWarning": 0}


def _show_warning(message, category, filename, lineno, file=None, line=None):
    name = getattr(category, "__name__", "")
    if name in _ONCE:
        _ONCE[name] += 1
        if _ONCE[name] > 1:
            return
    click.echo(f"delis: warning: {message}", err=True)


def _repeated_warnings() -> None:
    n = _ONCE["MountingWarning"] - 1
    if n > 0:
        click.echo(f"delis: warning: and {n} more scan{'s' if n > 1 else ''} whose road does not lie where the "
                   f"defaults assume (mounting height?), each shifted likewise", err=True)
    for k in _ONCE:
        _ONCE[k] = 0


def main(argv=None) -> None:
    """Entry point: user errors become one line on stderr and a non-zero exit."""
    import warnings

    from ..heap import keep_freed_memory

    warnings.showwarning = _show_warning
    keep_freed_memory()   # each scan's arrays reuse the last one's pages (delis/heap.py)
    try:
        try:
            cli.main(args=argv, prog_name="delis", standalone_mode=False)
        finally:
            _repeated_warnings()
    except SystemExit as e:
        # click turns a BrokenPipeError into a silent exit 1: `delis segment scan | head -1` is no error.
        # click < 8.5 exits inside its `except OSError`, 8.5 after it (no __context__ then); both
        # first wrap sys.stdout in their _PacifyFlushWrapper
        if e.code == 1 and (isinstance(e.__context__, BrokenPipeError)
                            or type(sys.stdout).__name__ == "_PacifyFlushWrapper"):
            _stdout_to_devnull()
            sys.exit(0)
        raise
    except click.exceptions.Abort as e:
        ki = e.__cause__ or e.__context__
        if not getattr(ki, "delis_reported", False):  # a batch has already said what was finished
            click.echo("delis: interrupted", err=True)
        sys.exit(130)
    except click.ClickException as e:
        e.show()
        sys.exit(e.exit_code)
    except DelisError as e:
        # an option's fault (delis.config.OptionError) is worded in the flags here, in keywords in Python
        text = e.worded(lambda n: "--" + n.replace("_", "-")) if hasattr(e, "worded") else str(e)
        click.echo(f"delis: error: {text}", err=True)
        if getattr(e, "delis_note", None):
            click.echo(e.delis_note, err=True)
        sys.exit(e.exit_code)
    except ModuleNotFoundError as e:
        if not (e.name or "").startswith(("delis._native", "delis._lzf")):
            raise
        click.echo(f"delis: error: {e.msg}", err=True)   # the kernels not built (see delis._UnbuiltKernels)
        sys.exit(1)
    except BrokenPipeError:
        # `delis segment ... | head`: the reader went away; that is not an error of ours. Nothing
        # more may reach the closed pipe (Python's flush at exit would fail and exit 1)
        _stdout_to_devnull()
        sys.exit(0)
    except OSError as e:
        # a place that cannot be written (a full disk, /dev/full) reached without a file name
        # of ours: one line, not a traceback
        where = e.filename if e.filename is not None else "standard output"
        click.echo(f"delis: error: {where}: cannot write: {e.strerror or e}", err=True)
        _stdout_to_devnull()
        sys.exit(1)
    try:
        sys.stdout.flush()   # what is still buffered fails here, not in Python's exit
    except BrokenPipeError:
        _stdout_to_devnull()
    except OSError as e:
        click.echo(f"delis: error: standard output: cannot write: {e.strerror or e}", err=True)
        _stdout_to_devnull()
        sys.exit(1)


def _stdout_to_devnull() -> None:
    """Point standard output at /dev/null, so that the interpreter's flush at exit cannot fail."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass
