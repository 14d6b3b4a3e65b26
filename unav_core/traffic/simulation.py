"""One libsumo run with an ``edgeData`` recording (a :class:`SimulationJob`), in a fresh Python process.

libsumo allows one simulation per process, so :func:`record_traffic` runs :func:`simulate` through
:func:`unav_core.traffic.isolation.run_isolated` and reads back its statistics.
"""

from __future__ import annotations

import json
import sys
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

from ..cache import atomic_write_text
from .isolation import run_isolated
from .tools import SumoError, tail, tool_env


@dataclass(frozen=True)
class SimulationJob:
    """What one traffic recording runs: SUMO's inputs, where its outputs go, and its timing."""

    city: str
    """City key (for error messages)."""
    folder: Path
    """Working folder: the ``edgeData`` definition, SUMO's error log and statistics, the result."""
    net_file: Path
    """The SUMO network (``.net.xml``)."""
    routes: Path
    """The background demand (``.rou.xml``)."""
    edgedata: Path
    """Where SUMO writes the ``edgeData`` recording."""
    interval_s: float
    """Recording interval (the ``edgeData`` period)."""
    warmup_s: float
    """Seconds simulated before the recording begins."""
    end_s: float
    """Simulated time at which the run ends (warm-up plus recorded seconds)."""
    seed: int
    """SUMO's random seed."""
    step_length_s: float
    time_to_teleport_s: float
    mesoscopic: bool
    """Run SUMO's mesoscopic model instead of the microscopic one."""
    internal_links: bool
    """Microscopic only: keep junction-internal lanes."""


def simulate(job: SimulationJob) -> dict:
    """Run ``job`` with libsumo in this process (:func:`record_traffic` runs it in a child); returns
    SUMO's statistics and the run's timing. ``edgeData`` goes to ``job.edgedata``.

    Raises
    ------
    SumoError
        With SUMO's own message if the simulation fails.
    """
    import libsumo  # lazy: one instance per process, imported only in the child that runs it

    folder = Path(job.folder)
    additional = folder / "edgedata.add.xml"
    additional.write_text(
        f'<additional><edgeData id="unav" period="{job.interval_s:g}" begin="{job.warmup_s:g}" '
        f'end="{job.end_s:g}" file={quoteattr(str(job.edgedata))} excludeEmpty="true" '
        'writeAttributes="speed density entered sampledSeconds"/></additional>\n', encoding="utf-8")
    errlog = folder / "sumo.log"
    stats_file = folder / "stats.xml"
    args = ["sumo", "-n", str(job.net_file), "-r", str(job.routes), "-a", str(additional),
            "--begin", "0", "--end", f"{job.end_s:g}", "--seed", str(job.seed),
            "--step-length", f"{job.step_length_s:g}", "--time-to-teleport", f"{job.time_to_teleport_s:g}",
            "--no-step-log", "true", "--no-warnings", "true", "--error-log", str(errlog),
            "--statistic-output", str(stats_file), "--duration-log.statistics", "true"]
    if job.mesoscopic:
        args += ["--mesosim", "true", "--meso-junction-control", "true"]
    elif not job.internal_links:
        args += ["--no-internal-links", "true"]
    t0 = time.perf_counter()
    try:
        libsumo.start(args)
        steps, vehicle_steps, t = 0, 0, 0.0
        while t < job.end_s - 1e-9:
            libsumo.simulationStep()
            steps += 1
            vehicle_steps += libsumo.vehicle.getIDCount()
            t = libsumo.simulation.getTime()
        libsumo.close()
    except Exception as exc:  # libsumo raises TraCIException / FatalTraCIError with SUMO's message
        log = errlog.read_text(encoding="utf-8", errors="replace") if errlog.exists() else ""
        raise SumoError(f"{job.city}: sumo failed ({type(exc).__name__}: {exc})\n{tail(log)}") from None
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


def record_traffic(job: SimulationJob) -> dict:
    """Run :func:`simulate` in a fresh Python process (:func:`~unav_core.traffic.isolation.run_isolated`)
    and return its statistics.

    Raises
    ------
    SumoError
        With SUMO's error log and the child's stderr if the run failed.
    """
    folder = Path(job.folder)
    result_file = folder / "result.json"
    run = run_isolated(_simulate_into, job, result_file, folder=folder, env=tool_env())
    if run.returncode != 0 or not result_file.exists():
        log = folder / "sumo.log"
        text = log.read_text(encoding="utf-8", errors="replace") if log.exists() else ""
        raise SumoError(f"{job.city}: sumo run failed (exit {run.returncode}):\n"
                        f"{tail(run.stderr)}\n{tail(text)}".rstrip())
    return json.loads(result_file.read_text(encoding="utf-8"))


def _simulate_into(job: SimulationJob, result_file: Path) -> int:
    """The child's call: :func:`simulate`, its statistics written to ``result_file``; 1 on a SUMO failure."""
    try:
        stats = simulate(job)
    except SumoError as exc:
        print(exc, file=sys.stderr)
        return 1
    atomic_write_text(result_file, json.dumps(stats))
    return 0
