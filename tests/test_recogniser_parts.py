"""The trained recogniser's parts: features, the numpy network, its weights file, the fixed-lag decoder."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from lipsynch.client.analysis.features import BANDS, HOP, LogMelStream, log_mel
from lipsynch.client.analysis.fu_decoder import DecoderSettings, FixedLagDecoder
from lipsynch.client.analysis.phone_net import BUNDLED, NetMeta, PhoneNet, load
from lipsynch.client.training.data import PHONES
from lipsynch.common.errors import ModelError


def random_net(seed: int = 0, lookahead: int = 2) -> PhoneNet:
    rng = np.random.default_rng(seed)
    meta = NetMeta(PHONES, 8, (1, 2, 4), lookahead, BANDS)
    from lipsynch.client.analysis.phone_net import _expected_shapes

    shapes = _expected_shapes(meta)
    w = {k: rng.standard_normal(shape).astype(np.float32) * 0.3 for k, shape in shapes.items()}
    w["std"] = np.abs(w["std"]) + 1.0
    w["prior"] = np.full(len(PHONES), 1 / len(PHONES), dtype=np.float32)
    return PhoneNet(meta, w)


def test_streamed_features_equal_the_whole_recording_for_any_block_size(librivox_clips: list[Path]) -> None:
    from lipsynch.client.audio.files import read_audio_file

    x = read_audio_file(librivox_clips[0])[: 16000 * 3]
    whole = log_mel(x)
    assert whole.shape == (len(x) // HOP, BANDS) and np.all(np.isfinite(whole))
    for block in (1, 37, 160, 320, 1999):
        stream = LogMelStream()
        parts = [stream.feed(x[i : i + block]) for i in range(0, len(x), block)]
        assert np.allclose(np.concatenate(parts), whole, atol=1e-4), block


def test_silence_has_finite_features() -> None:
    f = log_mel(np.zeros(1600, dtype=np.int16))
    assert np.all(np.isfinite(f)) and np.ptp(f) == 0


def test_the_network_streamed_frame_by_frame_equals_the_whole_pass() -> None:
    net = random_net()
    feats = np.random.default_rng(1).standard_normal((150, BANDS)).astype(np.float32)
    whole = net.forward(feats)
    assert np.allclose(np.exp(whole).sum(axis=1), 1.0, atol=1e-4)
    stream = net.stream()
    sizes = [1, 2, 3, 7, 11, 30, 96]
    pieces, i = [], 0
    for n in sizes:
        pieces.append(stream.feed(feats[i : i + n]))
        i += n
    streamed = np.concatenate(pieces)
    assert streamed.shape == whole.shape
    assert np.allclose(streamed, whole, atol=1e-5)


def test_the_output_depends_on_no_frame_after_it() -> None:
    net = random_net()
    feats = np.random.default_rng(2).standard_normal((80, BANDS)).astype(np.float32)
    changed = feats.copy()
    changed[50:] += 5.0
    a, b = net.forward(feats), net.forward(changed)
    assert np.allclose(a[:50], b[:50]) and not np.allclose(a[50:], b[50:])


def test_weights_round_trip_and_a_bad_file_is_refused_with_a_reason(tmp_path: Path) -> None:
    net = random_net()
    path = tmp_path / "net.npz"
    net.save(path)
    again = load(path)
    feats = np.random.default_rng(3).standard_normal((20, BANDS)).astype(np.float32)
    assert np.array_equal(again.forward(feats), net.forward(feats))

    with pytest.raises(ModelError, match="no such weights file"):
        load(tmp_path / "missing.npz")
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(path.read_bytes()[:300])
    with pytest.raises(ModelError, match="corrupt|not a readable"):
        load(truncated)
    text = tmp_path / "text.npz"
    text.write_text("not weights")
    with pytest.raises(ModelError):
        load(text)

    def rewrite(name: str, change: dict[str, np.ndarray | None]) -> Path:
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
        for k, v in change.items():
            if v is None:
                arrays.pop(k)
            else:
                arrays[k] = v
        out = tmp_path / name
        np.savez(out, **arrays)  # type: ignore[arg-type]
        return out

    with pytest.raises(ModelError, match="shape"):
        load(rewrite("shape.npz", {"out_b": np.zeros(3, dtype=np.float32)}))
    with pytest.raises(ModelError, match="missing"):
        load(rewrite("missing_array.npz", {"b1_w": None}))
    nan = net.w["in_b"].copy()
    nan[0] = np.nan
    with pytest.raises(ModelError, match="finite"):
        load(rewrite("nan.npz", {"in_b": nan}))
    with np.load(path) as z:
        meta = json.loads(z["meta"].tobytes())
    meta["version"] = 99
    with pytest.raises(ModelError, match="version 99"):
        load(rewrite("version.npz", {"meta": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)}))
    with pytest.raises(ModelError, match="no meta"):
        load(rewrite("nometa.npz", {"meta": None}))
    assert zipfile.is_zipfile(path)


def test_the_shipped_weights_load_and_are_small() -> None:
    net = load(BUNDLED)
    assert BUNDLED.stat().st_size <= 5 * 1024 * 1024
    assert 100_000 <= net.parameters <= 1_000_000
    assert net.meta.classes == PHONES
    assert net.meta.lookahead * 10 <= 100  # ms of look-ahead


def one_hot(sequence: list[tuple[str, int]], sharp: float = 0.9) -> np.ndarray:
    rows = []
    for phone, n in sequence:
        row = np.full(len(PHONES), (1 - sharp) / (len(PHONES) - 1))
        row[PHONES.index(phone)] = sharp
        rows += [np.log(row)] * n
    return np.asarray(rows, dtype=np.float32)


def test_the_decoder_decides_each_frame_exactly_lag_frames_later_and_never_changes_it() -> None:
    logp = one_hot([("SIL", 20), ("M", 8), ("AA", 15), ("SIL", 10)])
    uniform = np.log(np.full(len(PHONES), 1 / len(PHONES)))
    for lag in (0, 1, 3, 6):
        dec = FixedLagDecoder(PHONES, uniform, DecoderSettings(lag=lag))
        decided: list[str] = []
        for i, row in enumerate(logp):
            got = dec.feed(row[None])
            assert len(got) == (1 if i >= lag else 0)
            decided += got
        decided += dec.finish()
        assert decided == ["rest"] * 20 + ["m"] * 8 + ["AA"] * 15 + ["rest"] * 10


def test_a_short_closure_survives_the_switch_penalty_and_flicker_does_not() -> None:
    uniform = np.log(np.full(len(PHONES), 1 / len(PHONES)))
    closure = one_hot([("AA", 10), ("P", 3), ("AA", 10)], sharp=0.6)
    flicker = one_hot([("AA", 10), ("EH", 1), ("AA", 10)], sharp=0.6)
    s = DecoderSettings(lag=3, switch_penalty=4.0, closure_bonus=2.0)

    def run(logp: np.ndarray) -> list[str]:
        dec = FixedLagDecoder(PHONES, uniform, s)
        return dec.feed(logp) + dec.finish()

    assert "p" in run(closure)
    assert "EH" not in run(flicker)


def test_the_pose_cost_leans_to_the_mouth_that_looks_like_the_likely_phones() -> None:
    from lipsynch.client.analysis.fu_decoder import pose_distances

    d = pose_distances(["AA", "p", "IY"], ["AA", "rest", "IY", "h"])
    assert d[0, 0] == 0 and d[1, 1] == 0 and d[2, 2] == 0 and d[0, 1] > 3  # AA's jaw is 4.25 deg open
    uniform = np.log(np.full(len(PHONES), 1 / len(PHONES)))
    # torn between AA and AE (both wide open) and a slightly likelier, nearly closed IY: the pose cost
    # shows an open mouth
    row = np.full(len(PHONES), 0.01)
    row[PHONES.index("AA")], row[PHONES.index("AE")], row[PHONES.index("IY")] = 0.3, 0.3, 0.35
    logp = np.log(np.tile(row / row.sum(), (20, 1))).astype(np.float32)
    plain = FixedLagDecoder(
        PHONES, uniform, DecoderSettings(lag=2, prior_weight=0.0, closure_bonus=0.0, pose_weight=0.0)
    )
    posed = FixedLagDecoder(
        PHONES, uniform, DecoderSettings(lag=2, prior_weight=0.0, closure_bonus=0.0, pose_weight=1.0)
    )
    assert set(plain.feed(logp) + plain.finish()) == {"IY"}
    assert set(posed.feed(logp) + posed.finish()) <= {"AA", "AE"}
