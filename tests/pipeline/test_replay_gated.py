"""replay's closing lines count the windows the gate called out_of_distribution as valid
windows it gated, not as "0 of N windows valid: no reason recorded"; and the bundled
sample recordings are those ``make recordings`` writes with the current vehicle file."""

from __future__ import annotations

import contextlib
import io
import json
import re
from pathlib import Path

import numpy as np
from cli_corpus import assert_one_line, make_table, replay_argv

from tracksense.pipeline.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_a_replay_the_gate_rejects_entirely_says_so(corpus, tmp_path, one_openmp_thread):
    from tracksense.classifiers.gate import DistanceGate
    from tracksense.classifiers.persistence import save_model
    from tracksense.classifiers.reference import GradientBoostingReference

    table = make_table(np.random.default_rng(0))  # 3 runs per class: a fitted gate
    model = GradientBoostingReference(max_iter=5, n_threads=1).fit(table)
    gate = DistanceGate().fit(table)
    assert gate.unfit_reason_ is None
    gate.threshold_ = 1e-9  # a gate that accepts no window: every one out_of_distribution
    path = save_model(model, tmp_path / "strict.tsm", training_table=table, gate=gate)
    argv = replay_argv(corpus, path)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in argv])
    assert_one_line(code, err.getvalue(), argv)
    reasons = [json.loads(line)["reason"] for line in out.getvalue().splitlines()]
    windows = [r for r in reasons if not r.startswith("stale")]
    assert code == 0 and windows and set(windows) == {"out_of_distribution"}
    n = len(windows)
    assert re.search(rf"\({n} valid, {n} of them out_of_distribution\)", err.getvalue()), err
    assert "windows valid" not in err.getvalue() and "no reason recorded" not in err.getvalue()


def test_the_bundled_samples_carry_a_run_id_and_the_current_vehicle_file():
    """``make recordings`` after a change of the bundled vehicle file: extract + train of
    the samples would otherwise note 'another version of the bundled vehicle'."""
    from mcap.reader import make_reader

    from tracksense.config import load_vehicle_config
    from tracksense.drivers.recording.reader import embedded_vehicle, vehicle_toml_of
    from tracksense.drivers.recording.writer import META_RUN_ID

    paths = sorted((ROOT / "recordings").glob("*.mcap"))
    assert [p.stem for p in paths] == ["asphalt", "gravel", "mud", "sand"]
    current = load_vehicle_config()
    for path in paths:
        with path.open("rb") as f:  # read back by the format's own library
            metadata = {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
        run_ids = [m.get(META_RUN_ID) for m in metadata.values()]
        assert any(isinstance(r, str) and re.fullmatch(r"[0-9a-f]{32}", r) for r in run_ids)
        vehicle = embedded_vehicle(path, vehicle_toml_of(metadata))
        assert vehicle is not None and vehicle.digest == current.digest, path
