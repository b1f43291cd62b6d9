# SPDX-License-Identifier: GPL-3.0-or-later
"""Compiles one generated kernel source into its cache library; run by compiled.py as a script (stdlib only, so
it also runs detached, with no package on its path).

    python -I cc_job.py [--nice] [--lock LOCK] [--serial FILE] CC SOURCE LIBRARY FLAGS...

--serial: wait for an exclusive lock on FILE first (POSIX), so background compiles run one after another.

Writes LIBRARY atomically (a temporary name, then a rename), removes SOURCE and LOCK whatever happens, and exits
with the compiler's code. A failed compile leaves its reason (the compiler's output) in LIBRARY.log.
"""
import os
import subprocess
import sys


def main(argv: list[str]) -> int:
    lock = None
    if argv and argv[0] == "--nice":
        argv = argv[1:]
        if hasattr(os, "nice"):
            os.nice(10)
    if argv and argv[0] == "--lock":
        lock, argv = argv[1], argv[2:]
    serial = None
    if argv and argv[0] == "--serial":
        serial, argv = argv[1], argv[2:]
    cc, src, lib, flags = argv[0], argv[1], argv[2], argv[3:]
    if serial:
        try:
            import fcntl
            gate = open(serial, "a")
            fcntl.flock(gate, fcntl.LOCK_EX)        # held until this process ends
        except (ImportError, OSError):
            pass
    tmp = f"{lib}.{os.getpid()}.tmp"
    try:
        try:
            run = subprocess.run([cc, *flags, src, "-o", tmp], stdin=subprocess.DEVNULL, capture_output=True)
            rc, output = run.returncode, run.stdout + run.stderr
        except OSError as e:
            rc, output = 127, str(e).encode()
        if rc == 0:
            os.replace(tmp, lib)
        else:
            with open(f"{lib}.log", "wb") as log:
                log.write(output[-4000:] or f"exit code {rc}".encode())
        sys.stderr.buffer.write(output)           # (compile_now reports it)
        return rc
    finally:
        for path in (tmp, src, lock):
            if path:
                try:
                    os.unlink(path)
                except OSError:
                    pass


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
