"""One episode of one controller, and everything recorded of it (`run_one`).

The episode runs in this process (libsumo runs one simulation per process; `signal_marl.pool`
runs many in worker processes). Its records (`RunRecord`): the run's
summary row, the steps, the greens, every vehicle demanded and the seconds spent at each queue length.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from signal_marl.controllers import Controller, ControllerContext
from signal_marl.environment import parallel_env
from signal_marl.registry import Scenario, spec
from signal_marl.rendering import SumoView
from signal_marl.results import RunRecord, mean_or_nan


def controller_context(env, seed: int | None = None) -> ControllerContext:
    """What a controller may know before the episode: plan, timings, demand per lane, topology."""
    return ControllerContext(
        agents=tuple(env.possible_agents),
        timings=env.timings,
        phase_lanes=env.phase_lanes,
        lane_volumes_veh_h=env.lane_volumes_veh_h(),
        downstream=env.downstream_lanes,
        lane_travel_s=env.lane_travel_s,
        phase_green_s=env.phase_green_s,
        phase_cycle=env.phase_cycle,
        seed=seed,
        phase_groups=env.phase_groups,
        duration_s=float(env.duration_s),
        backend=env.config.backend,
    )


def run_one(
    controller: Controller,
    scenario_id: str | Scenario,
    period: str,
    seed: int,
    duration_s: int | None = None,
    each_second: Callable[[SumoView], None] | None = None,
) -> RunRecord:
    """Run one episode of ``period`` (any ``demand`` value) with ``controller`` and collect its records;
    the scenario is an id, a ``.sumocfg`` path or a `Scenario`.
    ``duration_s`` ends the episode early; ``each_second(view)`` is called with the environment's
    `SumoView` after every simulated second (to record a video)."""
    scenario = spec(scenario_id)
    timings = scenario.timings.for_agent(controller.decision_s, controller.max_out)
    start, owner = time.perf_counter(), os.getpid()
    with tempfile.TemporaryDirectory(prefix="signal_marl-eval-") as folder:
        env = parallel_env(
            scenario_id, demand=period, timings=timings, program=controller.program,
            action=getattr(controller, "action", "keep-change"),
            observation=controller.observation, output_dir=Path(folder), measure=True, duration_s=duration_s,
        )  # fmt: skip
        if each_second is not None:
            env.view.listeners.append(lambda: each_second(env.view))
        try:
            observations, infos = env.reset(seed=seed)
            controller.reset(controller_context(env, seed))
            groups = env.phase_groups
            lanes = env.sensor_lanes
            lanes_of_group = {
                a: {g: [i for p, gg in enumerate(groups[a]) if gg == g for i in env.phase_lanes[a][p]]
                    for g in dict.fromkeys(groups[a])}
                for a in env.possible_agents
            }  # fmt: skip
            label = {"controller": controller.name, "period": period, "seed": seed}
            steps, previous = [], env.time_s
            while env.agents:
                observations, _, _, _, infos = env.step(controller.act(observations, infos))
                step_s = env.time_s - previous
                previous = env.time_s
                for agent, info in infos.items():
                    truth = info["true_queue_veh"]
                    row = {**label, "agent": agent, "time_s": env.time_s, "step_s": step_s,
                           "phase": int(info["phase"]), "queue_veh": float(truth.sum())}  # fmt: skip
                    for group, members in lanes_of_group[agent].items():
                        row[f"queue_{group}"] = float(truth[members].sum())
                    for lane, value in zip(lanes[agent], truth, strict=True):
                        row[f"q_{lane}"] = float(value)
                    steps.append(row)
            duration_s = env.time_s
            pending = env.pending_vehicles()
            greens = [
                {**label, **g, "green_s": g["end_s"] - g["start_s"],
                 "maxout_countdown_s": env.timings.max_green_s - (g["end_s"] - g["start_s"])}
                for g in env.green_log
            ]  # fmt: skip
            num_agents = len(env.possible_agents)
            queue_log = env.queue_log  # built from the per-second records at each read: read once
            queued_s = sum(int(log.sum()) for log in queue_log.values())  # every second from t = 0
            queue_seconds = [
                {**label, "agent": agent, "group": group, "queue_veh": queue, "seconds": seconds}
                for agent, log in queue_log.items()
                for group, members in lanes_of_group[agent].items()
                for queue, seconds in enumerate(np.bincount(log[:, members].sum(axis=1)).tolist())
                if seconds
            ]  # fmt: skip
        finally:
            if os.getpid() != owner:  # a forked child (signal_marl.simulation.fork_in_process) failed:
                os._exit(1)  # closing here would end the parent's run and delete its files
            env.close()  # SUMO writes its trip and statistics files here
        vehicles = _vehicle_rows(Path(folder) / "tripinfo.xml", pending, label)
        counts = _statistics(Path(folder) / "statistics.xml")
    arrived = [v for v in vehicles if v["status"] == "arrived"]
    summary = {
        **label,
        "mean_delay_s": mean_or_nan(v["delay_s"] for v in vehicles),
        "mean_queue_veh": queued_s / max(duration_s, 1) / num_agents,
        "throughput_veh": len(arrived),
        "vehicles": counts["loaded"],
        "arrived": len(arrived),
        "in_network": sum(v["status"] == "in_network" for v in vehicles),
        "not_inserted": len(pending),
        "teleports": counts["teleports"],
        "mean_travel_time_s": mean_or_nan(v["travel_time_s"] for v in arrived),
        "mean_waiting_s": mean_or_nan(v["waiting_s"] for v in vehicles if v["status"] != "not_inserted"),
        "mean_stops": mean_or_nan(v["stops"] for v in vehicles if v["status"] != "not_inserted"),
        "wall_s": time.perf_counter() - start,
    }
    return RunRecord(summary, steps, greens, vehicles, queue_seconds)


def _vehicle_rows(tripinfo: Path, pending: Mapping[str, float], label: dict) -> list[dict[str, Any]]:
    rows = []
    for trip in ET.parse(tripinfo).getroot().iter("tripinfo"):
        a = trip.attrib
        arrived = float(a["arrival"]) >= 0
        rows.append({
            **label, "vehicle": a["id"], "status": "arrived" if arrived else "in_network",
            "depart_s": float(a["depart"]), "arrival_s": float(a["arrival"]) if arrived else math.nan,
            "travel_time_s": float(a["duration"]),
            "delay_s": float(a["timeLoss"]) + float(a["departDelay"]),
            "waiting_s": float(a["waitingTime"]), "stops": int(a["waitingCount"]),
        })  # fmt: skip
    for vehicle, waited in sorted(pending.items()):
        rows.append({
            **label, "vehicle": vehicle, "status": "not_inserted", "depart_s": math.nan,
            "arrival_s": math.nan, "travel_time_s": math.nan, "delay_s": float(waited),
            "waiting_s": math.nan, "stops": 0,
        })  # fmt: skip
    return rows


def _statistics(path: Path) -> dict[str, int]:
    root = ET.parse(path).getroot()
    vehicles, teleports = root.find("vehicles"), root.find("teleports")
    return {"loaded": int(vehicles.get("loaded")), "teleports": int(teleports.get("total"))}
