"""`granwarp` with a signal sent to itself at one well-defined point of a run (tests/test_signals.py).

    python signal_points.py POINT SIGNAL granwarp-arguments...

The signal is raised with signal.raise_signal, so that its handler runs right there, before the call
returns: inside the import machinery, a weakref callback or a __del__ (where Python drops what a handler
raises), the kernels' load, a row of a recorded pile, rerun's flush, the close of the recording, the
summary's write (also with a second signal in
the clean-up that follows), between the recording's digest and the summary, at the start of the pair's commit and at each of its renames (also with a full disk at
the second), once the files are written, at the lock's `with` exit or in its release, in an exit hook,
or in Python's shutdown.
"""

import os
import signal
import sys
import threading
import weakref
from pathlib import Path

POINT, SIGNAL, *ARGS = sys.argv[1:]
SIG = getattr(signal, SIGNAL)
_fired = []


def fire() -> None:
    if not _fired:
        _fired.append(POINT)
        sys.stderr.flush()
        signal.raise_signal(SIG)


def in_weakref_callback() -> None:
    """The handler runs inside a weakref callback, as in the import system's module-lock callback."""

    class Obj:
        pass

    o = Obj()
    ref = weakref.ref(o, lambda r: fire())
    del o
    assert ref() is None


def in_del() -> None:
    """The handler runs inside a __del__, as in rerun's RecordingStream.__del__."""

    class Dies:
        def __del__(self):
            fire()

    Dies()


def _import_point(fire_how):
    class Finder:
        def find_spec(self, name, path=None, target=None):
            if name == "granwarp.workflows.outputs" and not _fired:
                fire_how()
            return None

    sys.meta_path.insert(0, Finder())


def _wrap(owner, name, before=None, after=None, nth=1):
    orig = getattr(owner, name)
    calls = []

    def wrapped(*a, **k):
        calls.append(1)
        if before and len(calls) == nth:
            before()
        out = orig(*a, **k)
        if after and len(calls) == nth:
            after()
        return out

    setattr(owner, name, wrapped)


def setup() -> None:
    if POINT == "import":
        _import_point(fire)
    elif POINT == "import-callback":
        _import_point(in_weakref_callback)
    elif POINT == "kernel-load":
        from warp._src import context

        _wrap(context.Module, "load", before=fire)
    elif POINT in ("row", "row-callback", "row-del"):
        from granwarp.io import recording

        how = {"row": fire, "row-callback": in_weakref_callback, "row-del": in_del}[POINT]
        _wrap(recording.Recorder, "rows", before=how)
    elif POINT == "solve":
        from granwarp.engine import ensemble

        _wrap(ensemble, "run_batch", before=fire)
    elif POINT == "figure":
        from granwarp.core import plotting

        _wrap(plotting, "save", before=fire, nth=2)  # once the first figure is written
    elif POINT == "flush":
        import rerun as rr

        _wrap(rr.RecordingStream, "flush", before=fire)
    elif POINT == "close":
        # the recording's close runs in a thread that the main thread joins: the signal comes meanwhile
        import rerun as rr

        orig = rr.RecordingStream.disconnect

        def slow_disconnect(self):
            threading.Timer(0.1, lambda: (_fired.append(POINT), os.kill(os.getpid(), SIG))).start()
            threading.Event().wait(0.5)
            return orig(self)

        rr.RecordingStream.disconnect = slow_disconnect
    elif POINT == "summary":
        from granwarp.io import summary

        _wrap(summary, "write_table", before=fire)
    elif POINT == "digest":
        # the recording's sha256 taken, at the line that begins the summary's write
        import linecache

        def at_line(frame, event, arg):
            line = linecache.getline(frame.f_code.co_filename, frame.f_lineno).strip()
            if event == "line" and line.startswith("save_summary("):
                fire()
            return at_line

        def calls(frame, event, arg):
            if frame.f_code.co_name in ("commit_pair", "_commit_pair") and "outputs" in frame.f_code.co_filename:
                return at_line
            return None

        sys.settrace(calls)
    elif POINT == "cleanup":
        # a signal in the summary's write, and a second one in the clean-up that it sets off
        from granwarp.io import recording, summary

        _wrap(summary, "write_table", before=fire)
        _wrap(recording.Recorder, "abort", before=lambda: signal.raise_signal(SIG))
    elif POINT == "commit-start":
        # the pair's commit called, before it holds the signals back
        from granwarp.workflows import outputs

        _wrap(outputs, "commit_files", before=fire)
    elif POINT in ("first-rename", "between-renames", "second-rename", "enospc-and-signal"):
        # at a rename (or link) that puts a file of the pair in place: before the summary's, after it,
        # after the recording's; or after the summary's with a full disk at the recording's
        import errno

        from granwarp.core import files

        def put(how, src, dst, **k):
            at = Path(dst).suffix if str(src).endswith(".tmp") and not str(dst).endswith(".tmp") else None
            if POINT == "first-rename" and at == ".h5":
                fire()
            if POINT == "enospc-and-signal" and at == ".rrd":
                raise OSError(errno.ENOSPC, "No space left on device", str(dst))
            out = getattr(os, how)(src, dst, **k)
            if (POINT in ("between-renames", "enospc-and-signal") and at == ".h5") or (
                POINT == "second-rename" and at == ".rrd"
            ):
                fire()
            return out

        class OsWithASignal:
            def __getattr__(self, name):
                return getattr(os, name)

            @staticmethod
            def replace(a, b):
                return put("replace", a, b)

            @staticmethod
            def link(a, b, **k):
                return put("link", a, b, **k)

        files.os = OsWithASignal()
    elif POINT == "written":
        from granwarp.cli import simulate

        _wrap(simulate, "print_summary", before=fire)
    elif POINT == "lock-release":
        # the lock's release, once the files are written and said (its unlink, before it removes the lock)
        real_unlink = Path.unlink

        def unlink(self, *a, **k):
            if self.name.startswith(".") and self.name.endswith(".lock"):
                fire()
            return real_unlink(self, *a, **k)

        Path.unlink = unlink
    elif POINT == "lock-exit":
        # at the very call of the lock's `with` exit, before its generator resumes (its clean-up skipped)
        import contextlib

        real_exit = contextlib._GeneratorContextManager.__exit__

        def exit_(self, typ, value, tb):
            if typ is None and getattr(self.gen, "__name__", "") == "locked":
                fire()
            return real_exit(self, typ, value, tb)

        contextlib._GeneratorContextManager.__exit__ = exit_
    elif POINT == "exit-hook":
        # an exit hook registered once the handlers are in place (as rerun's is)
        import atexit

        from granwarp.cli import signals

        _wrap(signals, "install", after=lambda: atexit.register(fire))
    elif POINT == "shutdown":
        # once the last exit hook has run (Python's own clean-up): marked in the file `fired`
        from granwarp.cli import signals

        _wrap(signals, "_ignore_from_now", after=lambda: (open("fired", "w").close(), fire()))
    else:
        raise SystemExit(f"unknown point {POINT}")


if __name__ == "__main__":
    import atexit

    atexit.register(lambda: _fired or sys.stderr.write(f"signal_points: {POINT} was never reached\n"))
    setup()
    sys.argv = ["granwarp", *ARGS]
    from granwarp.cli.main import main

    main()
