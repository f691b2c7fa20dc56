"""Figures for PNG files: matplotlib ``Figure`` objects without pyplot.

No display, no global figure registry to close, and matplotlib is imported on the first
figure, so commands and library calls that draw nothing do not pay its import time.
"""
from __future__ import annotations


def subplots(nrows: int = 1, ncols: int = 1, *, figsize=None, **kwargs):
    """A new figure and its axes, as ``matplotlib.pyplot.subplots`` returns them."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    return fig, fig.subplots(nrows, ncols, **kwargs)


class FigureWorker:
    """Draws figures in a child process that imports matplotlib while the parent works.

    Started (``start()``, or at once with ``start=True``) before a command's long work
    and before it starts threads, the child loads matplotlib on the other core and waits;
    ``draw(fn, *args)`` sends it a module-level drawing function and its arguments
    (pickled), ``close()`` waits until it has drawn everything and says whether it
    succeeded. Not started, without ``os.fork`` or with ``HOCP_FIGURES=inline``, the
    figures are drawn in this process instead.
    """

    def __init__(self, start: bool = True):
        self._pid, self._pipe, self._failed = None, None, False
        if start:
            self.start()

    def start(self) -> None:
        """Fork the child (once)."""
        import os

        if self._pid is not None or not hasattr(os, "fork") or \
                os.environ.get("HOCP_FIGURES") == "inline":
            return
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:                                    # the child
            import signal

            signal.signal(signal.SIGINT, signal.SIG_IGN)   # the parent handles Ctrl-C
            # nothing of the parent's but its pipe and the standard streams: another
            # worker's pipe held open here would keep that worker's close() waiting
            os.closerange(3, r)
            os.closerange(r + 1, max(os.sysconf("SC_OPEN_MAX"), r + 1))
            os._exit(_serve(r))
        os.close(r)
        self._pid, self._pipe, self._failed = pid, os.fdopen(w, "wb"), False

    def draw(self, fn, *args) -> None:
        """Draw ``fn(*args)`` (in the child, or here without one)."""
        if self._pipe is None:
            fn(*args)
            return
        import pickle

        try:
            pickle.dump((fn, args), self._pipe, protocol=pickle.HIGHEST_PROTOCOL)
            self._pipe.flush()
        except OSError:          # the child died (matplotlib failed): close() says so
            self._failed = True

    def close(self) -> bool:
        """Wait for the child; True if every figure was drawn."""
        import os

        if self._pid is None:
            return True
        try:
            self._pipe.close()
        except OSError:
            self._failed = True
        _, status = os.waitpid(self._pid, 0)
        self._pid = None
        return not self._failed and os.waitstatus_to_exitcode(status) == 0


def _serve(fd: int) -> int:
    """The worker: import matplotlib, then draw what arrives on ``fd`` until it closes."""
    import os
    import pickle

    try:
        import matplotlib.figure  # noqa: F401  (the import is the point: done while waiting)
        from matplotlib.backends import backend_agg  # noqa: F401
        with os.fdopen(fd, "rb") as pipe:
            while True:
                try:
                    fn, args = pickle.load(pipe)
                except EOFError:
                    return 0
                fn(*args)
    except BaseException:          # noqa: BLE001 - the parent reports a failed figure
        return 1
