"""The dqlqr command line.

Started as the ``dqlqr`` script (or ``python -m dqlqr_cli.app``), a Ctrl-C while the command
line still imports its modules and parses its options, before a command's own handling
(:func:`dqlqr_cli.common.guarded`) begins, says ``dqlqr: interrupted`` and exits 130 as a
Ctrl-C does later (:func:`command_started` puts Python's own handler back then). Imported by
another program, nothing changes.
"""

import os as _os
import signal as _signal
import sys as _sys


def _interrupted_while_starting(signum: int, frame: object) -> None:
    _sys.stderr.write("dqlqr: interrupted\n")
    raise SystemExit(130)


#: Started as the ``dqlqr`` script (or ``python -m``), not imported by another program.
SCRIPT = _os.path.basename(_sys.argv[0] if _sys.argv else "") in ("dqlqr", "-m")
if SCRIPT:
    try:
        _signal.signal(_signal.SIGINT, _interrupted_while_starting)
    except ValueError:  # not the main thread
        pass


def command_started() -> None:
    """A command's own handling of Ctrl-C begins: Python's ``KeyboardInterrupt`` again."""
    try:
        if _signal.getsignal(_signal.SIGINT) is _interrupted_while_starting:
            _signal.signal(_signal.SIGINT, _signal.default_int_handler)
    except ValueError:  # not the main thread
        pass


def ignore_ctrl_c_from_now() -> None:
    """As the script, once what Ctrl-C asked for is done (a live run's arm stopped, its trace
    written): a Ctrl-C more, the second of two in a row often, would only cut the report or
    the interpreter's exit (exit -2, killed by SIGINT, instead of 130). Nothing when imported."""
    if SCRIPT:
        try:
            _signal.signal(_signal.SIGINT, _signal.SIG_IGN)
        except ValueError:  # not the main thread
            pass
