"""The ``decpomdp`` command's entry point (``[project.scripts]``): :func:`decpomdp.cli.main`, with
a Ctrl-C that comes while the package is still being imported ending as quietly as one during the
work (a line on stderr, exit status 130) instead of with a traceback.

It lives outside the package because nothing inside it runs before the package's imports: this
module imports the command line inside :func:`main`, where the interrupt can be caught.  (The
console script's own first line, which imports this module of one ``import sys``, is the only
moment left where Python itself reports a Ctrl-C.)
"""

import signal
import sys

#: Exit status of a command stopped by Ctrl-C (as :data:`decpomdp.cli.EXIT_INTERRUPTED`).
EXIT_INTERRUPTED = 130


def main(argv=None) -> int:
    """Run the command line; 130 where Ctrl-C comes during its imports.

    Examples
    --------
    >>> main(["info", "--list"]) == 0  # doctest: +ELLIPSIS
    broadcast ...
    True
    """
    interrupted = []

    def on_sigint(signum, frame):
        interrupted.append(signum)
        raise KeyboardInterrupt

    def on_unraisable(unraisable):
        # Raised where Python cannot propagate it (importlib's module-lock callbacks): it is
        # dropped there, and the flag ends the command once the imports return.
        if not issubclass(unraisable.exc_type, KeyboardInterrupt):
            previous_hook(unraisable)

    # A Ctrl-C inside an extension module's import (numpy's) can surface as that module's
    # ImportError instead of a KeyboardInterrupt: the flag tells the two apart.
    previous = signal.signal(signal.SIGINT, on_sigint)
    previous_hook, sys.unraisablehook = sys.unraisablehook, on_unraisable
    try:
        from decpomdp.cli import main as command_line
    except KeyboardInterrupt:
        interrupted.append(signal.SIGINT)
    except ImportError:
        if not interrupted:
            raise
    finally:
        signal.signal(signal.SIGINT, previous)
        sys.unraisablehook = previous_hook
    if interrupted:
        sys.stderr.write("decpomdp: interrupted\n")
        return EXIT_INTERRUPTED
    return command_line(argv)


if __name__ == "__main__":
    sys.exit(main())
