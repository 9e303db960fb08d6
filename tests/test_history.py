"""The one history builder: segments, min_obs / max_obs, views, targets and truth."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from prlp.errors import InputError, SchemaError
from prlp.features.causal import CAUSAL_COLUMNS, with_causal_columns
from prlp.history import build_histories, segments, view_columns

FPS = 6.5


def _track(n: int, track_id: str = "a", t0: float = 0.0) -> pd.DataFrame:
    t = t0 + np.arange(n) / FPS
    x = np.arange(n, dtype=float) + 10 * t0
    return pd.DataFrame(
        {"track_id": track_id, "frame": np.arange(n), "t": t, "x": x, "y": 0.0, "ego_speed": 2.0}
    ).assign(x_c=x + 100.0, y_c=-1.0, vx_c=0.0, vy_c=0.0, ttc_c=10.0)


def test_view_columns() -> None:
    assert view_columns(("x", "y", "ego_speed"), "runtime") == ("x_c", "y_c", "ego_speed")
    assert view_columns(("x", "y"), "paper") == ("x", "y")
    with pytest.raises(InputError, match="view"):
        view_columns(("x",), "oracle")


def test_segments_cut_at_track_changes_and_gaps() -> None:
    table = pd.concat([_track(3, "b"), _track(4, "a"), _track(2, "a", t0=5.0)])
    df, seg = segments(table.sample(frac=1.0, random_state=0), FPS)
    assert df["track_id"].tolist() == ["a"] * 6 + ["b"] * 3
    assert seg.tolist() == [0, 0, 0, 0, 1, 1, 2, 2, 2]


def test_origins_histories_and_targets() -> None:
    table = pd.concat([_track(8, "a"), _track(6, "a", t0=10.0), _track(3, "c")])
    h = build_histories(table, ("x", "y"), min_obs=4, max_obs=5, view="paper")
    # a#1: origins 3..7 (5), a#2: 3..5 (3), c: too short
    assert len(h) == 8
    assert h.lengths.tolist() == [4, 5, 5, 5, 5, 4, 5, 5]
    hist = h.histories()
    assert hist[0][:, 0].tolist() == [0, 1, 2, 3]
    assert hist[4][:, 0].tolist() == [3, 4, 5, 6, 7]
    targets = h.targets(3)
    assert targets[0].tolist() == [4, 5, 6]
    assert targets[4].tolist() == [-1, -1, -1]  # last row of the segment: nothing ahead
    assert (targets[5:] < 14).all()  # never into the next track
    future = h.future(3)
    assert np.isnan(future[4]).all() and future[0, :, 0].tolist() == [4, 5, 6]
    padded, lengths = h.padded()
    assert lengths.tolist() == h.lengths.tolist()
    assert padded.shape == (8, 5, 2)
    assert padded[0, :, 0].tolist() == [0, 0, 1, 2, 3]
    assert h.complete(3).origin.tolist() == [3, 4]  # 8-row segment: origins 3, 4 see 3 ahead
    assert h.complete(2).origin.tolist() == [3, 4, 5, 11]


def test_runtime_view_fills_model_columns_from_causal_columns() -> None:
    table = _track(6)
    h = build_histories(table, ("x", "y", "ego_speed"), min_obs=4, max_obs=6)
    assert h.view == "runtime"
    assert h.histories()[0].tolist() == [[100 + i, -1.0, 2.0] for i in range(4)]
    np.testing.assert_allclose(h.last_position(), [[103, -1], [104, -1], [105, -1]])
    np.testing.assert_allclose(h.future(1)[0], [[4, 0]])  # truth: whole-track columns
    np.testing.assert_allclose(h.state()[0], [103, -1, 0, 0, 10])


def test_errors_name_the_problem() -> None:
    with pytest.raises(SchemaError, match="x_c"):
        build_histories(_track(6).drop(columns="x_c"), ("x", "y"), min_obs=4, max_obs=6)
    with pytest.raises(InputError, match="min_obs"):
        build_histories(_track(6), ("x", "y"), min_obs=5, max_obs=4)


def test_with_causal_columns_keeps_row_order_and_follows_lines() -> None:
    table = pd.concat([_track(20, "a"), _track(15, "b")]).drop(columns=list(CAUSAL_COLUMNS))
    shuffled = table.sample(frac=1.0, random_state=1).reset_index(drop=True)
    out = with_causal_columns(shuffled, window_s=1.0, ttc_cap_s=10.0, fps=FPS)
    assert out["track_id"].tolist() == shuffled["track_id"].tolist()
    np.testing.assert_allclose(out["x_c"], shuffled["x"], atol=1e-9)  # a line is kept exactly


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.lists(st.sampled_from([1, 1, 1, 2, 5]), min_size=1, max_size=25), min_size=1,
             max_size=4),
    st.integers(2, 5),
    st.integers(0, 4),
)  # fmt: skip
def test_histories_never_cross_a_gap(steps: list[list[int]], min_obs: int, extra: int) -> None:
    """Random tracks with gaps (steps of 2 and 5 frames): every history and target stays in
    one evenly sampled segment, with min_obs..max_obs rows."""
    parts = []
    for i, track_steps in enumerate(steps):
        frames = np.cumsum([0, *track_steps])
        parts.append(
            pd.DataFrame({"track_id": f"t{i}", "frame": frames, "t": frames / FPS,
                          "x": frames.astype(float), "y": 0.0})
        )  # fmt: skip
    table = pd.concat(parts, ignore_index=True)
    h = build_histories(table, ("x", "y"), min_obs=min_obs, max_obs=min_obs + extra,
                        view="paper", fps=FPS)  # fmt: skip
    assert ((h.lengths >= min_obs) & (h.lengths <= min_obs + extra)).all()
    ids = h.table["track_id"].to_numpy()
    frames = h.table["frame"].to_numpy()
    for a, b in zip(h.first, h.origin, strict=True):
        assert (ids[a : b + 1] == ids[b]).all() and (np.diff(frames[a : b + 1]) == 1).all()
    targets = h.targets(3)
    for o, row in zip(h.origin, targets, strict=True):
        ok = row[row >= 0]
        assert (ids[ok] == ids[o]).all() and (
            frames[ok] - frames[o] == np.arange(1, len(ok) + 1)
        ).all()
    # every row that has min_obs contiguous rows up to it is an origin
    new = np.r_[True, (ids[1:] != ids[:-1]) | (np.diff(frames) != 1)]
    run = np.zeros(len(ids), dtype=int)
    for i in range(len(ids)):
        run[i] = 1 if new[i] else run[i - 1] + 1
    assert h.origin.tolist() == np.flatnonzero(run >= min_obs).tolist()
