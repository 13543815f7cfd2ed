"""Precision by measurement (perception.precision): the choice rule, the overrides, the cache."""
from __future__ import annotations

import json
import time

import numpy as np
import pytest
import torch

from perception import precision as P
from perception.erfnet import ERFNet
from perception.inference import DeviceUnavailable, Segmenter, resolve_device
from sim.core import machine

CPUINFO = """processor\t: 0
vendor_id\t: GenuineIntel
model name\t: Intel(R) Xeon(R) CPU @ 2.00GHz
flags\t\t: fpu sse avx2 avx512f avx512bw avx512_vnni

processor\t: 1
model name\t: other
"""


def test_emulated_bf16_four_times_slower_picks_fp32():
    """The Skylake-SP case: oneDNN runs bf16, emulated, 4x slower, with the same labels."""
    precision, reason = P.choose({"fp32": 171.0, "bf16": 684.0}, {"fp32": 1.0, "bf16": 0.999})
    assert precision == "fp32"
    assert reason.startswith("measured: fp32 171 ms vs bf16 684 ms")


def test_native_bf16_faster_and_agreeing_is_chosen():
    assert P.choose({"fp32": 134.0, "bf16": 40.0}, {"fp32": 1.0, "bf16": 0.995})[0] == "bf16"


def test_faster_candidate_whose_labels_disagree_is_not_chosen():
    precision, reason = P.choose({"fp32": 134.0, "bf16": 40.0}, {"fp32": 1.0, "bf16": 0.985})
    assert precision == "fp32"
    assert "98.5 % < 99 %" in reason


def test_a_lower_precision_must_be_clearly_faster():
    assert P.choose({"fp32": 100.0, "bf16": 97.0}, {"bf16": 1.0})[0] == "fp32"
    assert P.choose({"fp32": 100.0, "bf16": 94.0}, {"bf16": 1.0})[0] == "bf16"


def test_choose_needs_the_fp32_reference_and_words_rejections():
    with pytest.raises(ValueError, match="fp32"):
        P.choose({"bf16": 40.0}, {"bf16": 1.0})
    precision, reason = P.choose({"fp32": 171.0}, {}, {"bf16": "dropped after its first run (640 ms vs fp32's 171 ms)"})
    assert precision == "fp32"
    assert "bf16 dropped after its first run" in reason


def test_preselect_order_explicit_then_env_then_only_candidate():
    both = ("fp32", "bf16")
    assert P.preselect("bf16", both, "--precision", environ={P.PRECISION_ENV: "fp32"}).reason == "forced by --precision"
    env = P.preselect("auto", both, environ={P.PRECISION_ENV: "fp32"})
    assert (env.precision, env.source, env.reason) == ("fp32", "env", "forced by $UAVSIM_PRECISION=fp32")
    assert P.preselect("auto", both, environ={P.PRECISION_ENV: "auto"}) is None  # measured
    assert P.preselect("auto", both, environ={}) is None
    only = P.preselect("auto", ("fp32",), environ={})
    assert (only.precision, only.source) == ("fp32", "only candidate")
    with pytest.raises(ValueError, match="UAVSIM_PRECISION"):
        P.preselect("auto", both, environ={P.PRECISION_ENV: "int4"})
    with pytest.raises(ValueError, match="precision"):
        P.preselect("fp16", both, environ={})


def test_cpuinfo_model_and_flags(tmp_path):
    path = tmp_path / "cpuinfo"
    path.write_text(CPUINFO)
    info = machine.read_cpuinfo(path)
    assert machine.cpu_model(info) == "Intel(R) Xeon(R) CPU @ 2.00GHz"  # the first processor's
    assert machine.cpu_flags(info) == ["avx512_vnni", "avx512f", "avx2"]
    assert machine.read_cpuinfo(tmp_path / "absent") == {}
    assert machine.cpu_description(info).startswith("Intel(R) Xeon(R) CPU @ 2.00GHz (avx512_vnni, avx512f, avx2), ")


def test_measure_drops_a_candidate_slow_at_its_first_run_and_respects_the_budget():
    """Fake graphs and a fake clock: each step advances the clock by its graph's cost."""
    clock = [0.0]
    cost = {"fp32": 0.1, "bf16": 0.4}  # bf16 emulated: 4x slower
    labels = np.zeros((1, 4, 4), np.uint8)

    def step(p):
        clock[0] += cost[p]
        return p

    m = P.measure(step, lambda p, g: g, lambda g: (step(g), labels)[1], ("fp32", "bf16"), timer=lambda: clock[0])
    assert m.timings_ms == pytest.approx({"fp32": 100.0})
    assert m.complete  # bf16 was dropped on its merits: worth caching
    assert "first run" in m.rejected["bf16"]
    assert clock[0] == pytest.approx(0.1 * (1 + 1 + P.TIMED_RUNS) + 0.4)
    assert m.build_s["fp32"] == pytest.approx(0.2)
    assert m.overhead_s("fp32") == pytest.approx(0.1 * P.TIMED_RUNS + 0.4)  # beyond the warm-up's graph
    probed = []
    m = P.measure(step, lambda p, g: g, lambda g: (step(g), labels)[1], ("fp32", "bf16"), timer=lambda: clock[0],
                  probe=lambda p: (probed.append(p), step(p)))
    assert probed == ["fp32", "bf16"] and "dropped after its probe" in m.rejected["bf16"]
    assert m.overhead_s("fp32") == pytest.approx(0.1 * (1 + P.TIMED_RUNS) + 0.4)  # bf16's graph never built
    cost["fp32"] = 3.5  # one timed fp32 run spends the whole budget: bf16 is not even started
    m = P.measure(step, lambda p, g: g, lambda g: (step(g), labels)[1], ("fp32", "bf16"), timer=lambda: clock[0])
    assert len(m.timings_ms) == 1 and "budget" in m.rejected["bf16"]
    assert not m.complete  # a machine too busy to finish is not cached


class CountingTimer:
    def __init__(self) -> None:
        self.calls = 0

    def __call__(self) -> float:
        self.calls += 1
        return time.perf_counter()


def _net() -> ERFNet:
    torch.manual_seed(0)
    return ERFNet().eval()


def test_measured_choice_is_cached_and_reused(tmp_path, monkeypatch):
    """Real graphs on a small shape (eager, jit=False, to keep the test fast), bf16 a candidate (run
    natively or emulated, either way): the first Segmenter measures and writes the cache, the
    second reads it and measures nothing."""
    monkeypatch.delenv(P.PRECISION_ENV, raising=False)
    net, img = _net(), P.field_like_image(24, 32)
    first_timer = CountingTimer()
    first = Segmenter(model=net, threads=1, jit=False, candidates=("fp32", "bf16"), cache_dir=tmp_path, timer=first_timer)
    assert first.precision == "auto"
    labels = first.segment(img)
    assert first_timer.calls > 0 and first.precision in ("fp32", "bf16")
    assert first.precision_choice.source == "measured"
    assert first.precision_reason.startswith("measured: fp32 ")
    [entry] = (tmp_path / P.CACHE_FOLDER).glob("*.json")
    data = json.loads(entry.read_text())
    assert data["precision"] == first.precision and data["key"]["shape"] == [1, 24, 32]
    assert list(tmp_path.rglob("*.tmp*")) == []  # written atomically, nothing left beside it

    second_timer = CountingTimer()
    second = Segmenter(model=net, threads=1, jit=False, candidates=("fp32", "bf16"), cache_dir=tmp_path, timer=second_timer)
    again = second.segment(img)
    assert second_timer.calls == 0
    assert second.precision == first.precision and second.precision_choice.source == "cached"
    assert second.precision_reason.startswith("cached 20") and "measured: fp32" in second.precision_reason
    assert (again == labels).mean() >= 0.99

    other_shape = Segmenter(model=net, threads=1, jit=False, candidates=("fp32", "bf16"), cache_dir=tmp_path, timer=CountingTimer())
    other_shape.warmup(16, 24)  # another input shape is another machine key: measured again
    assert other_shape.precision_choice.source == "measured"
    assert len(list((tmp_path / P.CACHE_FOLDER).glob("*.json"))) == 2


def test_env_and_explicit_precision_skip_the_measurement(tmp_path, monkeypatch):
    net = _net()
    monkeypatch.setenv(P.PRECISION_ENV, "fp32")
    timer = CountingTimer()
    seg = Segmenter(model=net, jit=False, candidates=("fp32", "bf16"), cache_dir=tmp_path, timer=timer)
    assert (seg.precision, seg.precision_reason) == ("fp32", "forced by $UAVSIM_PRECISION=fp32")
    forced = Segmenter(model=net, precision="bf16", forced_by="--precision", jit=False, candidates=("fp32", "bf16"),
                       cache_dir=tmp_path, timer=timer)
    assert (forced.precision, forced.precision_reason) == ("bf16", "forced by --precision")
    seg.segment(P.field_like_image(16, 24))
    assert timer.calls == 0 and not (tmp_path / P.CACHE_FOLDER).exists()
    monkeypatch.setenv(P.PRECISION_ENV, "fp16")
    with pytest.raises(ValueError, match="UAVSIM_PRECISION"):
        Segmenter(model=net)


def test_cuda_without_a_gpu_is_a_clear_error():
    assert resolve_device("auto", cuda_available=False) == "cpu"
    assert resolve_device("auto", cuda_available=True) == "cuda"
    assert resolve_device("cpu", cuda_available=True) == "cpu"
    with pytest.raises(DeviceUnavailable, match="cuda asked for, but torch .* sees no CUDA GPU"):
        resolve_device("cuda", cuda_available=False)
    with pytest.raises(ValueError, match="device: expected one of auto, cpu, cuda"):
        resolve_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="sees no CUDA GPU"):
            Segmenter(model=_net(), device="cuda")


def test_results_written_before_precision_reason_and_device_still_read_back():
    import dataclasses

    from sim.mission.results import MissionSummary

    payload = {f.name: 0 for f in dataclasses.fields(MissionSummary) if f.default is dataclasses.MISSING}
    payload["time_s"] = {"total": 1.0, "flight": 1.0, "segmentation": 0.0, "planning": 0.0}
    old = MissionSummary.from_dict(payload, "old.json")
    assert (old.precision_reason, old.device) == ("", "")
    new = MissionSummary.from_dict({**payload, "precision_reason": "forced by --precision", "device": "cpu"})
    assert (new.precision_reason, new.device) == ("forced by --precision", "cpu")
    del payload["precision"]
    with pytest.raises(ValueError, match="old.json: not a complete mission summary"):
        MissionSummary.from_dict(payload, "old.json")
