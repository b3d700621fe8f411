"""The browser's third-party files (jsPsych 8 and its plugins; three.js and urdf-loader for the
arm's 3-D view), installed from npm (private).

``web/package.json`` and ``web/package-lock.json`` pin them; :func:`build_web` runs
``npm ci`` in ``web/``, copies the browser bundles into ``web/static/vendor/`` (git-ignored)
and bundles ``web/src/arm3d.js`` with three.js and urdf-loader into ``vendor/arm3d.js`` with
esbuild (pinned there too), which the server serves itself: no page loads anything from a CDN.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from .._errors import ConfigError

__all__ = ["VENDOR_FILES", "build_web", "vendor_ready"]

WEB = Path(__file__).parent / "web"
VENDOR = WEB / "static" / "vendor"

#: vendor file name -> path under ``web/node_modules``.
VENDOR_FILES = {
    "jspsych.js": "jspsych/dist/index.browser.min.js",
    "jspsych.css": "jspsych/css/jspsych.css",
    "plugin-survey-likert.js": "@jspsych/plugin-survey-likert/dist/index.browser.min.js",
    "plugin-survey-text.js": "@jspsych/plugin-survey-text/dist/index.browser.min.js",
}


#: the 3-D view's bundle (esbuild of web/src/arm3d.js with three.js and urdf-loader).
BUNDLE = "arm3d.js"


def vendor_ready() -> bool:
    return all((VENDOR / name).is_file() for name in (*VENDOR_FILES, BUNDLE))


def build_web(*, force: bool = False) -> Path:
    """Install the pinned npm packages (``npm ci``) and copy their bundles to the vendor folder.

    Raises:
        ConfigError: npm is missing or ``npm ci`` failed (the message says what to do).
    """
    if vendor_ready() and not force:
        return VENDOR
    npm = shutil.which("npm")
    if npm is None:
        raise ConfigError(
            "the study pages need jsPsych from npm, and npm is not installed "
            "(Debian: apt-get install -y npm); then run: choiceset study build-web"
        )
    proc = subprocess.run(
        [npm, "ci", "--ignore-scripts", "--no-audit", "--no-fund", "--loglevel=error"],
        cwd=WEB,
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        tail = " ".join((proc.stderr or proc.stdout).split())[-400:]
        raise ConfigError(f"npm ci failed in {WEB} (status {proc.returncode}): {tail}")
    VENDOR.mkdir(parents=True, exist_ok=True)
    for name, rel in VENDOR_FILES.items():
        src = WEB / "node_modules" / rel
        if not src.is_file():
            raise ConfigError(f"npm ci did not install {rel}; check web/package-lock.json")
        shutil.copyfile(src, VENDOR / name)
    esbuild = WEB / "node_modules" / ".bin" / "esbuild"
    proc = subprocess.run(
        [
            str(esbuild),
            str(WEB / "src" / "arm3d.js"),
            "--bundle",
            "--format=iife",
            "--minify",
            "--log-level=error",
            f"--outfile={VENDOR / BUNDLE}",
        ],
        cwd=WEB,
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        tail = " ".join((proc.stderr or proc.stdout).split())[-400:]
        raise ConfigError(f"esbuild could not bundle web/src/arm3d.js: {tail}")
    return VENDOR
