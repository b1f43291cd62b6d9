# SPDX-License-Identifier: GPL-3.0-or-later
"""A real Blender executable for the test tier: Debian trixie's `blender` (4.3, Python 3.13) in a debootstrap
chroot, with Xvfb and ImageMagick for GUI screenshots. Needs root. Cached and reused when present.

    python tools/real_blender.py provision        # build or update the chroot (about 5 min and 1.8 GB the first time)
    python tools/real_blender.py no-numpy         # a hard-linked copy of it without python3-numpy (seconds, ~0 MB)
    python tools/real_blender.py screenshots      # regenerate docs/images/ (batch renders and the GUI)
    python tools/real_blender.py run -- CMD ...   # run a command in the chroot, /proc, /dev and /sys mounted

The cache folder is $SANTOS_CACHE (default ~/.cache/santos-ergonomics); the chroot is its trixie-blender/, and
trixie-blender-no-numpy/ is the same system without numpy, as Debian's blender package installs it when
python3-numpy is not asked for (Debian's blender does not depend on it).
"""
from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CACHE = Path(os.environ.get("SANTOS_CACHE", Path.home() / ".cache" / "santos-ergonomics"))
CHROOT = CACHE / "trixie-blender"
NO_NUMPY = CACHE / "trixie-blender-no-numpy"
MIRROR = os.environ.get("SANTOS_DEBIAN_MIRROR", "http://deb.debian.org/debian")
PACKAGES = ("blender", "python3-numpy", "libgl1-mesa-dri", "libegl1", "libegl-mesa0", "libgbm1", "xvfb", "xauth",
            "imagemagick", "fonts-dejavu-core", "ca-certificates")
STAMP = "santos-packages.txt"


class ProvisionError(RuntimeError):
    """The chroot cannot be made here (not root, no debootstrap, no mirror)."""


def _sh(cmd: Sequence[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(list(cmd), capture_output=True, text=True, **kw)


def provision(log=print) -> Path:
    """The chroot with every package in PACKAGES: made with debootstrap if missing, topped up if a package is new."""
    stamp = CHROOT / STAMP
    have = set(stamp.read_text().split()) if stamp.exists() else set()
    if (CHROOT / "usr" / "bin" / "blender").exists() and set(PACKAGES) <= have:
        return CHROOT
    if os.geteuid() != 0:
        raise ProvisionError("provisioning the Blender chroot needs root (debootstrap, chroot, mount)")
    if (CHROOT / "usr" / "bin" / "blender").exists():
        missing = sorted(set(PACKAGES) - have)
        log(f"adding {', '.join(missing)} to {CHROOT}")
        with mounted():
            r = _sh(["chroot", str(CHROOT), "apt-get", "install", "-y", "--no-install-recommends", *missing])
        if r.returncode != 0:
            raise ProvisionError(f"apt-get in the chroot failed:\n{r.stdout[-2000:]}{r.stderr[-2000:]}")
    else:
        if shutil.which("debootstrap") is None:
            log("installing debootstrap")
            r = _sh(["apt-get", "install", "-y", "debootstrap"])
            if r.returncode != 0:
                _sh(["apt-get", "update"])
                r = _sh(["apt-get", "install", "-y", "debootstrap"])
            if r.returncode != 0:
                raise ProvisionError(f"cannot install debootstrap:\n{r.stderr[-2000:]}")
        partial = CHROOT.with_name(CHROOT.name + ".partial")
        if partial.exists():
            shutil.rmtree(partial)
        CACHE.mkdir(parents=True, exist_ok=True)
        log(f"debootstrap trixie into {partial} (a few minutes)")
        t0 = time.time()
        r = _sh(["debootstrap", "--variant=minbase", "--include=" + ",".join(PACKAGES), "trixie", str(partial), MIRROR])
        if r.returncode != 0:
            raise ProvisionError(f"debootstrap failed:\n{r.stdout[-3000:]}{r.stderr[-2000:]}")
        partial.rename(CHROOT)
        log(f"chroot ready in {time.time() - t0:.0f} s")
    stamp.write_text("\n".join(PACKAGES) + "\n")
    return CHROOT


def provision_without_numpy(log=print) -> Path:
    """NO_NUMPY: the chroot's files hard-linked into a second tree (no copy of the data), numpy removed from it.
    Remade when the chroot's package list changes."""
    provision(log)
    stamp = (CHROOT / STAMP).read_text()
    if (NO_NUMPY / STAMP).exists() and (NO_NUMPY / STAMP).read_text() == stamp:
        return NO_NUMPY
    partial = NO_NUMPY.with_name(NO_NUMPY.name + ".partial")
    for old in (partial, NO_NUMPY):
        if old.exists():
            shutil.rmtree(old)
    r = _sh(["cp", "-alx", str(CHROOT), str(partial)])          # -x: not into /proc, /dev, /sys if mounted
    if r.returncode != 0:
        raise ProvisionError(f"cannot make the hard-linked copy of the chroot: {r.stderr.strip()}")
    dist = partial / "usr" / "lib" / "python3" / "dist-packages"
    for p in dist.glob("numpy*"):
        shutil.rmtree(p)
    shutil.rmtree(partial / "tmp", ignore_errors=True)
    (partial / "tmp").mkdir(mode=0o1777)
    partial.rename(NO_NUMPY)
    log(f"made {NO_NUMPY} (the chroot without numpy)")
    return NO_NUMPY


@contextlib.contextmanager
def mounted(root: Path = CHROOT) -> Iterator[Path]:
    """/proc, /dev and /sys mounted in the chroot for the duration (unmounted again, even on errors). Where the
    machine forbids mounting (a container without the capability), Blender runs without them, with a warning."""
    points = [("proc", root / "proc", ["-t", "proc", "proc"]), ("dev", root / "dev", ["--bind", "/dev"]),
              ("sys", root / "sys", ["--bind", "/sys"])]
    done = []
    try:
        for _, target, how in points:
            if _sh(["mountpoint", "-q", str(target)]).returncode != 0:
                r = _sh(["mount", *how, str(target)])
                if r.returncode != 0:
                    print(f"warning: mount {target} failed ({r.stderr.strip()}); continuing without it",
                          file=sys.stderr)
                    continue
                done.append(target)
        yield root
    finally:
        for target in reversed(done):
            _sh(["umount", "-l", str(target)])


def run(args: Sequence[str], env: dict[str, str] | None = None, timeout: float = 600,
        root: Path = CHROOT) -> subprocess.CompletedProcess:
    """Run a command inside the chroot `root` with a clean environment (plus `env`); call within mounted()."""
    base = {"PATH": "/usr/local/bin:/usr/bin:/bin", "LANG": "C.UTF-8", "HOME": "/root"}
    base.update(env or {})
    return subprocess.run(["chroot", str(root), "/usr/bin/env", "-i", *[f"{k}={v}" for k, v in base.items()],
                           *args], capture_output=True, text=True, timeout=timeout)


def _root_of(path: Path) -> Path:
    """The chroot (CHROOT or NO_NUMPY) a host path lies in."""
    p = Path(path).resolve()
    for root in (NO_NUMPY, CHROOT):
        if p.is_relative_to(root.resolve()):
            return root
    raise ValueError(f"{path} is in no chroot")


def inside(path: Path) -> str:
    """The chroot's own path for a host path under CHROOT or NO_NUMPY."""
    return "/" + str(Path(path).resolve().relative_to(_root_of(path).resolve()))


# ---------------------------------------------------------------------------------------------------------
# What the test tier and the README's pictures do
# ---------------------------------------------------------------------------------------------------------

def workspace(name: str, root: Path = CHROOT) -> Path:
    """A fresh folder inside the chroot `root` (host path)."""
    w = root / "tmp" / name
    if w.exists():
        shutil.rmtree(w)
    w.mkdir(parents=True)
    return w


def blender_env(ws: Path) -> dict[str, str]:
    return {"BLENDER_USER_RESOURCES": inside(ws / "user"), "HOME": inside(ws / "home")}


def install_extension(ws: Path, zip_path: Path) -> subprocess.CompletedProcess:
    """`blender --command extension install-file` of the built zip into the workspace's user folder, enabled."""
    (ws / "home").mkdir(exist_ok=True)
    shutil.copy2(zip_path, ws / zip_path.name)
    root = _root_of(ws)
    r = run(["blender", "--background", "--command", "extension", "install-file", "--repo", "user_default",
             "--enable", inside(ws / zip_path.name)], env=blender_env(ws), root=root)
    if r.returncode == 0:          # no first-start splash over the GUI screenshot
        run(["blender", "--background", "--python-expr", "import bpy; bpy.context.preferences.view.show_splash = "
             "False; bpy.ops.wm.save_userpref()"], env=blender_env(ws), root=root)
    return r


def batch(ws: Path, tasks: Sequence[str], render: str = "animation", extra: Sequence[str] = ()) -> subprocess.CompletedProcess:
    """`blender --background --command santos predict` on task files (host paths, copied in)."""
    (ws / "tasks").mkdir(exist_ok=True)
    names = []
    for t in tasks:
        p = Path(t)
        if p.exists():
            shutil.copy2(p, ws / "tasks" / p.name)
        names.append(inside(ws / "tasks" / p.name))
    return run(["blender", "--background", "--command", "santos", "predict", *names, "--out", inside(ws / "out"),
                "--render", render, *extra], env=blender_env(ws), timeout=1200)


def image_stddev(path: Path) -> float:
    """ImageMagick's standard deviation of an image's pixels (0 for a blank image, up to 1)."""
    r = run(["convert", inside(path), "-format", "%[fx:standard_deviation]", "info:"], root=_root_of(path))
    if r.returncode != 0:
        raise RuntimeError(f"convert {path}: {r.stderr.strip()}")
    return float(r.stdout.strip())


GUI_SCRIPT = ROOT / "tests" / "blender_gui_scene.py"


def gui_screenshot(ws: Path, result_json: Path | None, out_png: Path, size: tuple[int, int] = (1600, 1000),
                   wait_s: float = 120) -> str:
    """Start Blender's full GUI under Xvfb with the add-on enabled, the rig added and `result_json` keyed, the
    Santos tab open and the heat map showing (with result_json None: only the Santos tab open); screenshot the X
    root window into out_png. Returns Blender's log."""
    script = GUI_SCRIPT
    shutil.copy2(script, ws / script.name)
    result_env = ""
    if result_json is not None:
        shutil.copy2(result_json, ws / "gui_result.json")
        result_env = f"SANTOS_GUI_RESULT={inside(ws)}/gui_result.json "
    ready = ws / "gui_ready"
    ready.unlink(missing_ok=True)
    env = blender_env(ws)
    script = f"""
Xvfb :77 -screen 0 {size[0]}x{size[1]}x24 -nolisten tcp > {inside(ws)}/xvfb.log 2>&1 &
XVFB=$!
sleep 2
DISPLAY=:77 {result_env}SANTOS_GUI_READY={inside(ready)} \\
  blender --python {inside(ws / script.name)} > {inside(ws)}/gui.log 2>&1 &
BL=$!
i=0
while [ ! -e {inside(ready)} ] && [ $i -lt {int(wait_s * 2)} ] && kill -0 $BL 2>/dev/null; do sleep 0.5; i=$((i+1)); done
sleep 3
DISPLAY=:77 import -window root {inside(ws)}/shot.png
kill $BL 2>/dev/null; sleep 2; kill -9 $BL 2>/dev/null; kill $XVFB 2>/dev/null
test -e {inside(ready)}
"""
    (ws / "gui.sh").write_text(script)
    r = run(["/bin/sh", inside(ws / "gui.sh")], env=env, timeout=wait_s + 60, root=_root_of(ws))
    log = (ws / "gui.log").read_text(errors="replace") if (ws / "gui.log").exists() else ""
    if r.returncode != 0 or not (ws / "shot.png").exists():
        raise RuntimeError(f"the GUI did not get ready:\n{r.stdout}{r.stderr}\n{log[-3000:]}")
    out_png.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy2(ws / "shot.png", out_png)
    return log


def screenshots() -> int:
    """docs/images/, from real Blender: the batch's contact sheet of the 500 N pull, the GUI after it, and the
    5th-percentile woman beside the 95th-percentile man doing the 1 kg curl."""
    provision()
    zips = sorted((ROOT / "dist").glob("*linux_x64.zip"))
    if not zips:
        r = subprocess.run([sys.executable, str(ROOT / "tools" / "build_extension.py"), "--platform", "linux-x64"])
        if r.returncode != 0:
            return r.returncode
        zips = sorted((ROOT / "dist").glob("*linux_x64.zip"))
    images = ROOT / "docs" / "images"
    images.mkdir(parents=True, exist_ok=True)
    with mounted():
        ws = workspace("santos-screenshots")
        r = install_extension(ws, zips[-1])
        if r.returncode != 0:
            print(r.stdout, r.stderr)
            return 1
        r = batch(ws, [str(ROOT / "solver" / "examples" / "lever_pull_500N.json")], render="stills")
        print(r.stdout[-1500:])
        if r.returncode != 0:
            print(r.stderr[-3000:])
            return 1
        out = ws / "out" / "lever_pull_500N"
        shutil.copy2(out / "contact_sheet.png", images / "lever_pull_500N_contact_sheet.png")
        gui_screenshot(ws, out / "result.json", images / "blender_gui_lever_pull_500N.png")
        # the 5th-percentile woman beside the 95th-percentile man, doing the 1 kg curl
        shutil.rmtree(ws / "out")
        r = batch(ws, [str(ROOT / "solver" / "examples" / "biceps_curl_1kg.json")], render="stills",
                  extra=("--bodies", "female-5,male-95", "--compare", "--resolution", "1200", "900"))
        print(r.stdout[-1500:])
        if r.returncode != 0 or not (ws / "out" / "biceps_curl_1kg" / "bodies.png").exists():
            print(r.stderr[-3000:])
            return 1
        shutil.copy2(ws / "out" / "biceps_curl_1kg" / "bodies.png", images / "biceps_curl_1kg_female5_male95.png")
    print(f"wrote {images}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("command", choices=("provision", "no-numpy", "screenshots", "run"))
    ap.add_argument("rest", nargs=argparse.REMAINDER)
    args = ap.parse_args(argv)
    try:
        if args.command == "provision":
            print(provision())
            return 0
        if args.command == "no-numpy":
            print(provision_without_numpy())
            return 0
        if args.command == "screenshots":
            return screenshots()
        provision()
        with mounted():
            rest = args.rest[1:] if args.rest[:1] == ["--"] else args.rest
            r = run(rest)
            sys.stdout.write(r.stdout)
            sys.stderr.write(r.stderr)
            return r.returncode
    except ProvisionError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
