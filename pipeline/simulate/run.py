"""``tracksense simulate``: simulated runs and campaigns written as real recordings."""

from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tracksense.config import VehicleConfig, load_vehicle_config
from tracksense.drivers.logger import StreamLogger, open_recording
from tracksense.drivers.recording.writer import META_RUN_ID, new_run_id
from tracksense.errors import TracksenseError, UsageError
from tracksense.pipeline.argtypes import check_output
from tracksense.pipeline.simulate.dynamics import simulate_run
from tracksense.pipeline.simulate.hardware import feed_logger, hardware_streams
from tracksense.pipeline.simulate.terrain import TERRAIN_NAMES, get_terrain
from tracksense.pipeline.simulate.world import SimulatedRun

__all__ = [
    "CampaignRun",
    "byte_size",
    "check_simulation_budget",
    "run_simulate",
    "run_truth",
    "simulate_campaign",
    "simulate_recording",
]

START_NS = 1_700_000_000_000_000_000


def simulate_recording(
    config: VehicleConfig,
    terrain: str | Sequence[tuple[str, float]],
    duration_s: float,
    out: str | Path,
    *,
    seed: int,
    scenario: str = "paper",
    keep_raw: bool = True,
    speed_range: tuple[float, float] | None = None,
    payload_kg: tuple[float, float] | None = None,
    truth: dict[str, Any] | None = None,
) -> Path:
    """Simulate one run and write it through the real decoders into ``out``.

    ``speed_range`` and ``payload_kg``: see :func:`~.dynamics.simulate_run`. ``truth``, if
    given, is filled with the run's ground truth (:func:`run_truth`).
    """
    run = simulate_run(
        config,
        terrain,
        duration_s,
        seed=seed,
        scenario=scenario,
        start_ns=START_NS,
        speed_range=speed_range,
        payload_kg=payload_kg,
    )
    if truth is not None:
        truth.update(run_truth(run))
    streams = hardware_streams(config, run, seed=seed)
    label = terrain if isinstance(terrain, str) else None
    created = _dt.datetime.fromtimestamp(START_NS / 1e9, _dt.UTC).isoformat(timespec="seconds")
    schedule = terrain if isinstance(terrain, str) else ",".join(f"{t}:{s:g}" for t, s in terrain)
    meta = {
        "source": "simulator",
        "created": created,  # from the simulated clock, so a seed gives identical bytes
        "seed": str(seed),
        "scenario": scenario,
        "terrain_schedule": schedule,
        **({"speed_range": f"{speed_range[0]:g},{speed_range[1]:g}"} if speed_range else {}),
        **({"payload_kg": f"{run.params['payload_kg']:.3f}"} if payload_kg else {}),
    }
    # a run id as the recorder's, derived from all that makes the bytes: a seed's are the same
    key = [config.digest, repr(float(duration_s)), str(keep_raw), *sorted(meta.items())]
    meta[META_RUN_ID] = new_run_id(repr(key))
    writer = open_recording(str(out), config, label=label, metadata=meta)
    logger = StreamLogger(writer, config, keep_raw=keep_raw)
    try:
        if label is None:
            t = START_NS
            for name, seconds in terrain:  # type: ignore[union-attr]
                writer.write_label(t, name, source="simulator")
                t += int(seconds * 1e9)
        feed_logger(logger, streams)
    finally:
        logger.close()
    return Path(out)


def run_truth(run: SimulatedRun) -> dict[str, Any]:
    """Ground truth of a run, JSON-ready: payload, mass and per terrain the simulator's
    parameters in Wong's units (c kPa, phi deg, k_c kN/m^(n+1), k_phi kN/m^(n+2), K m),
    the external motion resistance ``mu_ground`` and the total ``mu_total`` (ground plus
    running gear, per unit weight, mean over moving samples)."""
    p = run.params
    out: dict[str, Any] = {"payload_kg": p["payload_kg"], "mass_kg": p["mass_kg"], "terrains": {}}
    for name in p["terrains"]:
        mdl = get_terrain(name)
        sel = (run.label == name) & np.isfinite(run.true_mu_r)
        out["terrains"][name] = {
            "rigid": mdl.rigid,
            "n": mdl.n,
            "k_c": mdl.k_c / 1e3,
            "k_phi": mdl.k_phi / 1e3,
            "c_kpa": mdl.cohesion / 1e3,
            "phi_deg": mdl.phi_deg,
            "K": mdl.shear_k,
            "mu_t": mdl.mu_t,
            "mu_ground": p["true_mu_ground"][name],
            "mu_total": float(np.mean(run.true_mu_r[sel])) if sel.any() else float("nan"),
        }
    return out


@dataclass(frozen=True)
class CampaignRun:
    terrain: str
    index: int
    seed: int
    path: Path
    truth: dict[str, Any] = field(default_factory=dict, compare=False)


def _one(args: tuple[Any, ...]) -> dict[str, Any]:
    config_src, terrain, duration, out, seed, scenario, keep_raw, speeds, payload = args
    config = load_vehicle_config(config_src or None)
    truth: dict[str, Any] = {}
    try:
        simulate_recording(
            config,
            terrain,
            duration,
            out,
            seed=seed,
            scenario=scenario,
            keep_raw=keep_raw,
            speed_range=speeds,
            payload_kg=payload,
            truth=truth,
        )
    except TracksenseError as err:  # a campaign's failure names its run
        raise type(err)(f"campaign run {Path(out).name} ({terrain}, seed {seed}): {err}") from err
    return truth


def campaign_run_name(terrain: str, i: int) -> str:
    """The file name of run ``i`` of ``terrain`` in a campaign."""
    return f"{terrain}_{i:02d}.mcap"


def simulate_campaign(
    out_dir: str | Path,
    *,
    config_source: str | None = None,
    runs_per_terrain: int = 10,
    duration_s: float = 120.0,
    seed: int = 1,
    scenario: str = "paper",
    terrains: Sequence[str] = TERRAIN_NAMES,
    workers: int = 1,
    keep_raw: bool = True,
    progress: bool = True,
    speed_range: tuple[float, float] | None = None,
    payload_kg: tuple[float, float] | None = None,
) -> list[CampaignRun]:
    """Labelled runs on every terrain; run i of terrain k gets its own derived seed.

    ``speed_range`` and ``payload_kg``: see :func:`~.dynamics.simulate_run`. Each run's
    ground truth (:func:`run_truth`) is in its :attr:`CampaignRun.truth`.
    """
    from tqdm import tqdm

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    runs = [
        CampaignRun(t, i, seed * 100_003 + k * 1000 + i, out / campaign_run_name(t, i))
        for k, t in enumerate(terrains)
        for i in range(runs_per_terrain)
    ]
    jobs = [
        (
            config_source or "",
            r.terrain,
            duration_s,
            str(r.path),
            r.seed,
            scenario,
            keep_raw,
            speed_range,
            payload_kg,
        )
        for r in runs
    ]
    bar = tqdm(total=len(jobs), desc="simulate", unit="run", disable=not progress)
    truths: list[dict[str, Any]] = []
    if workers > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for truth in pool.map(_one, jobs):
                truths.append(truth)
                bar.update()
    else:
        for job in jobs:
            truths.append(_one(job))
            bar.update()
    bar.close()
    return [dataclasses.replace(r, truth=t) for r, t in zip(runs, truths, strict=True)]


# What one sample (an IMU sample or a motor sample of one side) of a simulated run costs,
# measured on the bundled vehicle (60 s vs 240 s runs): the simulator holds a run in memory
# (~640 B a sample) and the recording keeps ~74 B a sample with raw streams.
SIM_BYTES_PER_SAMPLE_RAM = 700
SIM_BYTES_PER_SAMPLE_DISK = 80


def _available_memory() -> int | None:
    """MemAvailable [bytes] of this machine (Linux), else None."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def check_simulation_budget(
    config: VehicleConfig, duration_s: float, *, runs: int, workers: int, out: str | Path
) -> None:
    """Refuse, before any work, a simulation that cannot fit in memory or on disk.

    Raises
    ------
    TracksenseError
        One line with the estimate and what is available.
    """
    import shutil

    rate = config.sensors.imu_rate_hz + 2 * config.sensors.motor_rate_hz  # samples/s
    samples = duration_s * rate
    ram = samples * SIM_BYTES_PER_SAMPLE_RAM * min(workers, runs)
    free_ram = _available_memory()
    if free_ram is not None and ram > free_ram:
        raise TracksenseError(
            f"{duration_s:g} s at {rate:g} samples/s needs ~{byte_size(ram)} of memory "
            f"({byte_size(free_ram)} available): simulate shorter runs"
        )
    disk = samples * SIM_BYTES_PER_SAMPLE_DISK * runs
    folder = Path(out)
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    free_disk = shutil.disk_usage(folder if folder.exists() else ".").free
    if disk > free_disk:
        # one run is also live's schedule and record's session: no "run(s)"
        what = (
            f"{runs} runs of {duration_s:g} s need"
            if runs > 1
            else f"{duration_s:g} s of simulated data needs"
        )
        raise TracksenseError(
            f"{what} ~{byte_size(disk)} on disk ({byte_size(free_disk)} free in {folder})"
        )


def byte_size(n: float) -> str:
    """``n`` bytes for a person, in the largest unit it reaches (GiB, MiB, KiB): a budget
    of a few MiB is not "0.0 GiB"."""
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{n:.0f} bytes"


def _simulated(path: Path) -> bool:
    # the recording's own metadata says who wrote it (a recorder's split sand_0000.mcap
    # has a campaign-like name)
    from mcap.reader import make_reader

    from tracksense.drivers.recording import topics

    try:
        with open(path, "rb") as f:
            for m in make_reader(f).iter_metadata():
                if m.name == topics.METADATA_RECORDING:
                    return m.metadata.get(topics.META_SOURCE) == "simulator"
    except Exception:  # unreadable, unfinished: not a run this campaign wrote
        return False
    return False


def campaign_runs_in(out_dir: str | Path, terrains: Sequence[str] = TERRAIN_NAMES) -> list[Path]:
    """The simulated recordings in ``out_dir`` named as a campaign names its runs
    (``<terrain>_NN.mcap``, the metadata's source the simulator)."""
    folder = Path(out_dir)
    if not folder.is_dir():
        return []
    return sorted(
        p
        for t in terrains
        for p in folder.glob(f"{t}_*.mcap")
        if p.stem[len(t) + 1 :].isdigit() and _simulated(p)
    )


def _clear_campaign(out_dir: str | Path, names: Sequence[Path], overwrite: bool) -> None:
    # a second campaign into the same folder would leave the first one's extra runs (and
    # its other durations) beside the new ones, and `extract DIR/*.mcap` would mix them;
    # a file of another origin under a name the campaign writes is never replaced
    foreign = [p for p in names if p.exists() and not _simulated(p)]
    if foreign:
        raise TracksenseError(
            f"{foreign[0]} is not a simulated run and a campaign would write over it: "
            "choose another --out-dir"
        )
    old = campaign_runs_in(out_dir)
    if not old:
        return
    if not overwrite:
        raise TracksenseError(
            f"{out_dir} already holds {len(old)} campaign run(s) (e.g. {old[0].name}): "
            "choose an empty folder, or --overwrite to replace them"
        )
    for path in old:
        path.unlink()


def run_simulate(args: argparse.Namespace) -> int:
    if args.campaign:
        if not args.out_dir:
            raise UsageError("--campaign needs --out-dir DIR")
        check_simulation_budget(
            load_vehicle_config(args.config),
            args.duration,
            runs=args.runs_per_terrain * len(TERRAIN_NAMES),
            workers=args.workers,
            out=args.out_dir,
        )
        names = [
            Path(args.out_dir) / campaign_run_name(t, i)
            for t in TERRAIN_NAMES
            for i in range(args.runs_per_terrain)
        ]
        _clear_campaign(args.out_dir, names, args.overwrite)
        runs = simulate_campaign(
            args.out_dir,
            config_source=args.config,
            runs_per_terrain=args.runs_per_terrain,
            duration_s=args.duration,
            seed=args.seed,
            scenario=args.scenario,
            workers=args.workers,
            keep_raw=not args.no_raw,
            progress=not args.quiet,
        )
        print(f"{len(runs)} labelled runs in {args.out_dir}")
        return 0
    if not args.terrain or not args.output:
        raise UsageError("a single run needs --terrain NAME and -o FILE (or use --campaign)")
    check_output(args.output, [args.config], overwrite=args.overwrite)
    config = load_vehicle_config(args.config)
    check_simulation_budget(config, args.duration, runs=1, workers=1, out=args.output)
    path = simulate_recording(
        config,
        args.terrain,
        args.duration,
        args.output,
        seed=args.seed,
        scenario=args.scenario,
        keep_raw=not args.no_raw,
    )
    print(f"{args.terrain}: {args.duration:g} s -> {path}")
    return 0
