# SPDX-License-Identifier: GPL-3.0-or-later
"""Build the Blender extension: one zip per platform in dist/, with the pinned casadi and scipy wheels.

    python tools/build_extension.py [--platform linux-x64 ...] [--output-dir dist]

0. Builds the human body mesh data (tools/build_body_mesh.py) unless it is current.
1. Downloads the casadi and scipy wheels pinned in pyproject.toml for each platform and for CPython 3.11 and 3.13
   (Blender 4.2 to 5.0 bundle 3.11; 5.1 and Debian's Blender packages use 3.13) into wheels/ (a cache, never
   committed). casadi's wheel is stable-ABI, one per platform; scipy has one per Python. numpy is not bundled:
   Blender has it.
2. Copies the source into build/extension/ with a manifest listing those wheels (the committed
   blender_manifest.toml lists none, so it validates without them).
3. Runs Blender's own extension tool (blender_ext.py from the bpy module's bundled scripts, or
   `blender --command extension` where a Blender binary is given with --blender) with --split-platforms.
Exit code 0 on success; a failed download or build exits non-zero and leaves no zip behind.
"""
from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PLATFORMS = {   # Blender platform -> pip platform tags (any of them)
    "linux-x64": ["manylinux_2_28_x86_64", "manylinux_2_27_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64"],
    "windows-x64": ["win_amd64"],
    "macos-arm64": ["macosx_14_0_arm64", "macosx_12_0_arm64", "macosx_11_0_arm64"],
}
MATCH = {"linux-x64": ("manylinux", "x86_64"), "windows-x64": ("win_amd64",), "macos-arm64": ("macosx", "arm64")}
BUNDLED = ("casadi", "scipy")
PYTHONS = ("3.11", "3.13")      # Blender 4.2-5.0 (and Blender builds on 3.11); Blender 5.1+ and Debian's Blender 4.3
SKIP = {".git", ".venv", "build", "dist", "wheels", "out", "__pycache__", ".pytest_cache", "tests", "docs", "bench",
        "tools"}


def pins() -> list[str]:
    """The pinned requirements of the bundled packages, from pyproject.toml (the one place versions live)."""
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    out = [d for d in deps if re.split(r"[=<>!~ ]", d, maxsplit=1)[0].lower() in BUNDLED]
    if len(out) != len(BUNDLED) or not all("==" in d for d in out):
        sys.exit(f"pyproject.toml must pin {', '.join(BUNDLED)} with ==; found {out}")
    return out


def download(platform: str, wheels: Path) -> list[Path]:
    """The platform's wheels for every Python in PYTHONS, downloaded into `wheels` unless already there."""
    wheels.mkdir(exist_ok=True)
    want = pins()
    out: list[Path] = []
    for py in PYTHONS:
        tag = "cp" + py.replace(".", "")

        def present() -> list[Path]:
            found = []
            for req in want:
                name, version = req.split("==")
                match = [w for w in wheels.glob(f"{name}-{version}-*.whl") if all(k in w.name for k in MATCH[platform])
                         and (f"-{tag}-" in w.name or ("-abi3-" in w.name and _abi3_covers(w.name, tag)))]
                if match:
                    found.append(sorted(match)[0])
            return found

        have = present()
        if len(have) < len(want):
            cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--disable-pip-version-check", "--no-deps",
                   "--only-binary=:all:", "--python-version", py, "--implementation", "cp", "-d", str(wheels)]
            for t in PLATFORMS[platform]:
                cmd += ["--platform", t]
            r = subprocess.run(cmd + want, capture_output=True, text=True)
            if r.returncode != 0:
                sys.exit(f"downloading the {platform} wheels for Python {py} failed:\n{r.stderr.strip()}")
            have = present()
        if len(have) < len(want):
            sys.exit(f"no {platform} wheels for Python {py} and {want} in {wheels}")
        out += [w for w in have if w not in out]
    return out


def _abi3_covers(name: str, tag: str) -> bool:
    """A stable-ABI wheel (cpXY-abi3) serves every CPython from XY on."""
    m = re.search(r"-cp(\d)(\d+)-abi3-", name)
    return bool(m) and (int(m.group(1)), int(m.group(2))) <= (int(tag[2]), int(tag[3:]))


def blender_ext() -> list[str]:
    """The command of Blender's extension tool, from the bpy module."""
    r = subprocess.run([sys.executable, "-c", "import bpy, os; print(os.path.join(bpy.utils.system_resource('SCRIPTS'),"
                        " 'addons_core', 'bl_pkg', 'cli', 'blender_ext.py'))"], capture_output=True, text=True)
    path = r.stdout.strip().splitlines()[-1] if r.returncode == 0 and r.stdout.strip() else ""
    if not path or not Path(path).is_file():
        sys.exit("Blender's extension tool was not found: install the bpy module (pip install bpy==4.5.15) or pass "
                 "--blender PATH")
    return [sys.executable, path]


def stage(wheels: list[Path], dest: Path) -> None:
    if dest.exists():
        shutil.rmtree(dest)

    def ignore(folder: str, names: list[str]) -> set[str]:
        top = Path(folder).resolve() == ROOT
        return {n for n in names if n in {"__pycache__", ".pytest_cache"} or n.endswith((".pyc", ".zip", ".egg-info"))
                or (top and (n in SKIP or n.startswith(".")))}

    shutil.copytree(ROOT, dest, ignore=ignore)
    (dest / "wheels").mkdir()
    for w in wheels:
        shutil.copy2(w, dest / "wheels" / w.name)
    manifest = (ROOT / "blender_manifest.toml").read_text()
    listed = "wheels = [\n" + "".join(f'  "./wheels/{w.name}",\n' for w in wheels) + "]\n"
    marker = "# The casadi and scipy wheels are listed here by the extension build"
    lines = [listed if line.startswith(marker) else line + "\n" for line in manifest.splitlines()]
    (dest / "blender_manifest.toml").write_text("".join(lines))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platform", action="append", choices=sorted(PLATFORMS),
                    help="platforms to build (default: all in the manifest)")
    ap.add_argument("--output-dir", default=str(ROOT / "dist"))
    ap.add_argument("--blender", help="a Blender binary to build with instead of the bpy module's tool")
    args = ap.parse_args(argv)
    platforms = args.platform or list(PLATFORMS)
    # the human body mesh data (santos_addon/data/body_mesh.npz), built from MakeHuman's CC0 files unless current
    r = subprocess.run([sys.executable, str(ROOT / "tools" / "build_body_mesh.py")], capture_output=True, text=True)
    if r.returncode != 0:
        sys.stderr.write(r.stdout + r.stderr)
        return r.returncode
    wheels: list[Path] = []
    for p in platforms:
        wheels += download(p, ROOT / "wheels")
    work = ROOT / "build" / "extension"
    stage(wheels, work)
    out = Path(args.output_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    text = (work / "blender_manifest.toml").read_text()
    text = re.sub(r"^platforms = .*$", "platforms = [" + ", ".join(f'"{p}"' for p in platforms) + "]", text,
                  flags=re.M)
    (work / "blender_manifest.toml").write_text(text)
    if args.blender:
        cmd = [args.blender, "--factory-startup", "--command", "extension", "build"]
    else:
        tool = blender_ext()
        tags = Path(tool[1]).parents[3] / "modules" / "_bpy_internal" / "extensions" / "tags.py"
        cmd = tool + ["build", "--valid-tags", str(tags)]
    r = subprocess.run(cmd + ["--source-dir", str(work), "--output-dir", str(out), "--split-platforms"],
                       capture_output=True, text=True)
    sys.stdout.write(r.stdout)
    if r.returncode != 0:
        sys.stderr.write(r.stderr)
        return r.returncode
    for z in sorted(out.glob("*.zip")):
        print(f"built {z} ({z.stat().st_size / 1e6:.0f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
