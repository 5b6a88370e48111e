"""Headless Chromium, driven by its command line: the DOM after rendering and screenshots of pages.

No Python package is needed; Debian's ``chromium`` package provides the browser.
Each call uses its own throw-away profile, never the network, and ends within
``timeout`` seconds.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--hide-scrollbars",
         "--disable-extensions", "--disable-default-apps", "--mute-audio"]


class BrowserError(OSError):
    pass


def find_chromium() -> str | None:
    """The browser's path: $FMRC_CHROMIUM, else the first of NAMES on PATH."""
    env = os.environ.get("FMRC_CHROMIUM")
    if env:
        return env if shutil.which(env) else None
    return next((p for p in map(shutil.which, NAMES) if p), None)


def _run(extra: list[str], url: str, timeout: float) -> subprocess.CompletedProcess:
    exe = find_chromium()
    if exe is None:
        raise BrowserError(f"no Chromium found (looked for {', '.join(NAMES)}; Debian: apt-get install chromium)")
    with tempfile.TemporaryDirectory(prefix="fmrc-chromium-") as profile:
        try:
            out = subprocess.run([exe, *FLAGS, f"--user-data-dir={profile}", *extra, url], capture_output=True,
                                 timeout=timeout, stdin=subprocess.DEVNULL, cwd=profile)
        except subprocess.TimeoutExpired:
            raise BrowserError(f"chromium did not finish within {timeout:.0f} s on {url}") from None
        except OSError as exc:
            raise BrowserError(f"chromium could not be started: {exc}") from None
    if out.returncode != 0:
        tail = out.stderr.decode(errors="replace").strip().splitlines()[-3:]
        raise BrowserError(f"chromium exited with {out.returncode} on {url}: {' | '.join(tail)}")
    return out


def url_of(path: str | Path) -> str:
    return Path(path).resolve().as_uri()


def dump_dom(page: str | Path, timeout: float = 90.0) -> str:
    """The page's DOM as serialised HTML after Chromium loaded and rendered it."""
    return _run(["--dump-dom"], url_of(page), timeout).stdout.decode("utf-8", errors="replace")


def screenshot(page: str | Path, out: str | Path, size: tuple[int, int] = (1280, 1500),
               timeout: float = 90.0) -> Path:
    """A PNG of the page at the given window size."""
    out = Path(out).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    _run([f"--screenshot={out}", f"--window-size={size[0]},{size[1]}"], url_of(page), timeout)
    if not out.is_file():
        raise BrowserError(f"chromium wrote no screenshot of {page}")
    return out
