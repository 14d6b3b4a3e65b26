"""The SUMO installation: where its binaries and tool scripts are, the environment they need,
running one and reporting its failure (:class:`SumoError`)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path


class SumoError(RuntimeError):
    """A SUMO tool is missing or failed; the message names the city and quotes the tool."""


def sumo_home() -> Path:
    """The SUMO installation: ``$SUMO_HOME`` if set, else the ``eclipse-sumo`` wheel's folder."""
    env = os.environ.get("SUMO_HOME")
    if env:
        return Path(env)
    import sumo  # lazy: only where SUMO is used, and SUMO_HOME may point elsewhere

    return Path(sumo.SUMO_HOME)


def sumo_tool(name: str, *, city: str = "") -> Path:
    """Path of SUMO binary ``name`` (``netconvert``, ``duarouter``, ...) or tool script (``*.py``).

    Raises
    ------
    SumoError
        If it does not exist under :func:`sumo_home`.
    """
    home = sumo_home()
    path = home / ("tools" if name.endswith(".py") else "bin") / name
    if not path.is_file():
        raise SumoError(
            f"{city + ': ' if city else ''}SUMO {name} not found at {path}: SUMO_HOME={home} is not a "
            "SUMO installation; unset SUMO_HOME to use the eclipse-sumo wheel of the venv, or "
            "point it at a folder with bin/netconvert, bin/duarouter and tools/randomTrips.py"
        )
    return path


def sumo_version() -> str:
    """Version of the installed ``eclipse-sumo`` wheel (part of cache keys)."""
    from importlib.metadata import version

    return version("eclipse-sumo")


def tool_env() -> dict[str, str]:
    """Environment for SUMO tools: SUMO_HOME, and pyproj's data folder (else 'Cannot find proj.db')."""
    import pyproj.datadir  # lazy: heavy, only needed to start SUMO tools

    proj = pyproj.datadir.get_data_dir()  # PROJ_LIB too: the sumo binary's PROJ reads that name
    return {**os.environ, "SUMO_HOME": str(sumo_home()), "PROJ_DATA": proj, "PROJ_LIB": proj}


def libsumo_env() -> dict[str, str]:
    """Environment for a process that geo-converts with ``libsumo`` (``simulation.convertGeo``):
    :func:`tool_env` with ``PROJ_LIB`` at SUMO's own PROJ data, which libsumo's bundled PROJ reads
    (it ignores ``PROJ_DATA`` and wants its own ``proj.db``)."""
    return {**tool_env(), "PROJ_LIB": str(sumo_home() / "data" / "proj")}


def run_tool(args: list, *, city: str, what: str, cwd: Path | None = None) -> None:
    """Run a SUMO tool; on failure raise :class:`SumoError` with its own stderr."""
    try:
        proc = subprocess.run([str(a) for a in args], env=tool_env(), cwd=cwd, capture_output=True, text=True)
    except OSError as exc:
        raise SumoError(f"{city}: {what} could not start ({exc})") from exc
    if proc.returncode != 0:
        raise SumoError(f"{city}: {what} failed (exit {proc.returncode}):\n"
                        f"{tail(proc.stderr or proc.stdout)}")


def tail(text: str, n: int = 3000) -> str:
    """The last ``n`` characters of ``text`` (a tool's output quoted in an error message)."""
    text = text.strip()
    return text if len(text) <= n else "..." + text[-n:]
