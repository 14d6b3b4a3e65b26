"""One libsumo run with an ``edgeData`` recording, in a fresh Python process.

libsumo allows one simulation per process, so :func:`run_isolated` starts
``python -m unav_core.traffic spec.json`` (:mod:`unav_core.traffic.__main__`), which calls
:func:`simulate` and writes its statistics next to the spec.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path
from xml.sax.saxutils import quoteattr

from .tools import SumoError, tail, tool_env


def simulate(spec: dict) -> dict:
    """Run one SUMO simulation with libsumo (in a child process, see :func:`run_isolated`).

    ``spec`` holds the file names and the timing; ``edgeData`` goes to ``spec["edgedata"]``.
    """
    import libsumo  # lazy: one instance per process, imported only in the child that runs it

    additional = Path(spec["folder"]) / "edgedata.add.xml"
    additional.write_text(
        f'<additional><edgeData id="unav" period="{spec["interval_s"]:g}" begin="{spec["warmup_s"]:g}" '
        f'end="{spec["end_s"]:g}" file={quoteattr(str(spec["edgedata"]))} excludeEmpty="true" '
        'writeAttributes="speed density entered sampledSeconds"/></additional>\n', encoding="utf-8")
    errlog = Path(spec["folder"]) / "sumo.log"
    stats_file = Path(spec["folder"]) / "stats.xml"
    args = ["sumo", "-n", spec["net_file"], "-r", spec["routes"], "-a", str(additional),
            "--begin", "0", "--end", f"{spec['end_s']:g}", "--seed", str(spec["seed"]),
            "--step-length", f"{spec['step_length_s']:g}", "--time-to-teleport", f"{spec['time_to_teleport_s']:g}",
            "--no-step-log", "true", "--no-warnings", "true", "--error-log", str(errlog),
            "--statistic-output", str(stats_file), "--duration-log.statistics", "true"]
    if spec["mesoscopic"]:
        args += ["--mesosim", "true", "--meso-junction-control", "true"]
    elif not spec["internal_links"]:
        args += ["--no-internal-links", "true"]
    t0 = time.perf_counter()
    try:
        libsumo.start(args)
        steps, vehicle_steps, t = 0, 0, 0.0
        while t < spec["end_s"] - 1e-9:
            libsumo.simulationStep()
            steps += 1
            vehicle_steps += libsumo.vehicle.getIDCount()
            t = libsumo.simulation.getTime()
        libsumo.close()
    except Exception as exc:  # libsumo raises TraCIException / FatalTraCIError with SUMO's message
        log = errlog.read_text(encoding="utf-8", errors="replace") if errlog.exists() else ""
        raise SumoError(f"{spec['city']}: sumo failed ({type(exc).__name__}: {exc})\n{tail(log)}") from None
    wall = time.perf_counter() - t0
    stats = _read_statistics(stats_file)
    return {**stats, "sim_wall_s": wall, "steps": steps, "vehicle_steps": vehicle_steps,
            "steps_per_s": steps / wall, "mean_running": vehicle_steps / max(steps, 1)}


def _read_statistics(path: Path) -> dict:
    root = ET.parse(path).getroot()
    veh, tele, trip = root.find("vehicles"), root.find("teleports"), root.find("vehicleTripStatistics")
    return {"loaded": int(veh.get("loaded")), "inserted": int(veh.get("inserted")),
            "running_at_end": int(veh.get("running")), "waiting_at_end": int(veh.get("waiting")),
            "teleports": int(tele.get("total")), "teleports_jam": int(tele.get("jam")),
            "trip_speed_ms": float(trip.get("speed")), "trip_duration_s": float(trip.get("duration")),
            "trip_length_m": float(trip.get("routeLength")), "trip_time_loss_s": float(trip.get("timeLoss"))}


def run_isolated(spec: dict) -> dict:
    """Run :func:`simulate` in a fresh Python process (libsumo allows one instance per process).

    A new interpreter (``python -m unav_core.traffic spec.json``, :mod:`unav_core.traffic.__main__`)
    rather than a multiprocessing child: it needs no ``__main__`` guard in the caller's script, and
    SUMO's own stderr (fatal errors print there) is captured for the error message.
    """
    folder = Path(spec["folder"])
    spec_file, result_file = folder / "spec.json", folder / "result.json"
    spec_file.write_text(json.dumps({**spec, "result": str(result_file)}), encoding="utf-8")
    proc = subprocess.run([sys.executable, "-m", "unav_core.traffic", str(spec_file)], env=tool_env(),
                          capture_output=True, text=True)
    if proc.returncode != 0 or not result_file.exists():
        log = folder / "sumo.log"
        text = log.read_text(encoding="utf-8", errors="replace") if log.exists() else ""
        raise SumoError(f"{spec['city']}: sumo run failed (exit {proc.returncode}):\n"
                        f"{tail(proc.stderr)}\n{tail(text)}".rstrip())
    return json.loads(result_file.read_text(encoding="utf-8"))
