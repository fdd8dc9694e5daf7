"""The replay figure: axis labels with units, a legend entry per series drawn, nothing outside the frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from twinbench.output import figures


def _figure():  # type: ignore[no-untyped-def]
    t = np.arange(0.0, 3000.0, 3.0)
    y = 30.0 + np.sin(t / 300.0)
    y[(t >= 600) & (t < 700)] -= 4.0  # a lid dip
    models = {a: (y + 0.1, np.full(t.shape, 0.3)) for a in ("MDTS", "KF")}
    alarms = {
        "MDTS/nis": np.array([610.0, 640.0]),
        "MDTS/cusum": np.array([615.0]),
        "KF/nis": np.array([620.0, 2500.0]),
    }
    return figures.replay_axes(
        t,
        y,
        models,
        alarms,
        ((600.0, 700.0),),
        object_windows_s=((1500.0, 2000.0),),
        annotations=((2200.0, "set_temperature_desired 38"),),
    )


def _labelled(ax) -> set[str]:  # type: ignore[no-untyped-def]
    arts = [*ax.lines, *ax.collections, *ax.patches]
    return {a.get_label() for a in arts if a.get_label() and not a.get_label().startswith("_")}


def test_axis_labels_carry_units_and_every_series_has_a_legend_entry() -> None:
    fig = _figure()
    panels, zooms = fig.axes[:2], fig.axes[2:]
    assert all("(°C)" in ax.get_ylabel() for ax in panels) and "(°C)" in zooms[0].get_ylabel()
    assert "(min)" in panels[-1].get_xlabel()  # 50 min: minutes; over an hour: hours
    assert [z.get_title() for z in zooms] == ["lid open at 10.0 min", "object in the box at 25.0 min"]
    drawn = set().union(*(_labelled(ax) for ax in panels))
    assert {
        "reading",
        "prior T (alarm-free run)",
        "prior T ± 2σ",
        "alarm: nis",
        "alarm: cusum",
        "lid open",
        "object in the box",
        "annotation",
    } <= drawn
    (legend,) = fig.legends
    entries = [t.get_text() for t in legend.get_texts()]
    kinds = ["alarm in a window", "false alarm"]  # the two marker shapes
    assert sorted(entries) == sorted([*drawn, *kinds]) and len(entries) == len(set(entries))


def test_alarms_in_a_window_and_false_alarms_are_marked_apart_on_hours() -> None:
    t = np.arange(0.0, 3 * 3600.0, 3.0)
    y = 30.0 + np.sin(t / 600.0)
    alarms = {"KF/nis": np.array([3700.0, 3950.0, 9000.0])}  # two in [3600, 3900 + 60 s], one outside
    fig = figures.replay_axes(
        t, y, {"KF": (y, np.full(t.shape, 0.2))}, alarms, ((3600.0, 3900.0),), scoring=figures.ReplayScoring("nis")
    )
    panel = fig.axes[0]
    assert "(h)" in panel.get_xlabel() and panel.get_title().startswith("KF: prior of the run scored with nis")
    marks = {ln.get_marker(): ln.get_xdata() for ln in panel.lines if ln.get_marker() in ("v", "x")}
    np.testing.assert_allclose(marks["v"], [3700.0 / 3600.0, 3950.0 / 3600.0])
    np.testing.assert_allclose(marks["x"], [9000.0 / 3600.0])
    assert len(fig.axes) == 2  # one zoom panel for the one window


def test_nothing_outside_the_frame_and_the_legend_covers_no_panel(tmp_path: Path) -> None:
    fig = _figure()
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    frame = fig.bbox
    (legend,) = fig.legends
    boxes = [legend.get_window_extent(r)] + [ax.get_tightbbox(r) for ax in fig.axes]
    for b in boxes:
        assert b.x0 >= frame.x0 - 1 and b.y0 >= frame.y0 - 1 and b.x1 <= frame.x1 + 1 and b.y1 <= frame.y1 + 1, b
    lb = legend.get_window_extent(r)
    for ax in fig.axes:
        assert not lb.overlaps(ax.get_window_extent(r))
    # annotation texts stay inside their panel
    for ax in fig.axes:
        for txt in ax.texts:
            e, a = txt.get_window_extent(r), ax.get_window_extent(r)
            assert a.y0 - 1 <= e.y0 and e.y1 <= a.y1 + 1
    png = figures._save(fig, tmp_path, "replay")
    assert png.is_file() and (tmp_path / "replay.svg").is_file()


def test_replay_figure_writes_png_and_svg_by_default_one_drawing_each(tmp_path: Path) -> None:
    """The files of today (replay.png, replay.svg) at the figure's own size: the screen layout is
    explicit, so no tight-bbox pass (a second drawing per file); ``formats`` narrows the set."""
    import matplotlib.image as mpimg

    t = np.arange(0.0, 600.0, 3.0)
    y = 30.0 + np.sin(t / 60.0)
    models = {"MDTS": (y, np.full(t.shape, 0.3))}
    png = figures.replay_figure(t, y, models, {"MDTS/nis": np.array([300.0])}, ((200.0, 260.0),), tmp_path)
    assert png == tmp_path / "replay.png" and (tmp_path / "replay.svg").is_file()
    h, w = mpimg.imread(png).shape[:2]
    assert (w, h) == (10 * figures.SCREEN.dpi, round((1.0 + 2.3 + 2.2) * figures.SCREEN.dpi))  # + the zoom row
    only = tmp_path / "only"
    only.mkdir()
    figures.replay_figure(t, y, models, {}, None, only, formats=("png",))
    assert sorted(p.name for p in only.iterdir()) == ["replay.png"]
