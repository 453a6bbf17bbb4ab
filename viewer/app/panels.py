"""The viewer's panels: ImGui / ImPlot widgets that read :class:`~viewer.app.state.ViewerState` and call its methods.

Every change goes through a state method (``set_axis``, ``set_mode``, ``go_to_example``, ``set_solver``, ...), the
same ones scripted tests call. Panels keep no state of their own beyond widget scratch values.
"""

from __future__ import annotations

import time

import numpy as np
from imgui_bundle import imgui, implot

from viewer.app.state import LIGHTING_PRESETS, MODES, ViewerState
from viewer.core.kernels import KERNEL_NAMES, KERNELS
from viewer.core.posespace import POLYNOMIAL_DEGREES, POLYNOMIAL_NAMES, SIGMA_SLIDER_RANGE

ERROR_COLOR = imgui.ImVec4(1.0, 0.45, 0.40, 1.0)
WARN_COLOR = imgui.ImVec4(1.0, 0.80, 0.35, 1.0)
DIM_COLOR = imgui.ImVec4(0.65, 0.67, 0.72, 1.0)
CURRENT_COLOR = imgui.ImVec4(0.98, 0.85, 0.30, 1.0)
EXAMPLE_COLOR = imgui.ImVec4(0.45, 0.75, 1.0, 1.0)
SPINNER = "|/-\\"
PLOT_HEIGHT = 190
PAD_MARKER_RADIUS = 5  # pixels
PAD_LABEL_LIMIT = 16  # the pad labels every example up to this many; beyond, the one under the mouse
SMOOTHING_MAX = 1.0
WINDOW_BACKGROUND = (0.06, 0.06, 0.06, 1.0)  # set by the app's style: docked windows show the clear colour


def floating_background() -> None:
    """Fill the current window's background when it floats (undocked) over other content: the style leaves window
    backgrounds transparent, which only docked windows (laid side by side over the clear colour) can afford."""
    if imgui.is_window_docked():
        return
    pos, size = imgui.get_window_pos(), imgui.get_window_size()
    top = pos.y + imgui.get_frame_height()  # below the title bar, which Begin has drawn already
    imgui.get_window_draw_list().add_rect_filled(imgui.ImVec2(pos.x, top), imgui.ImVec2(pos.x + size.x, pos.y + size.y),
                                                 imgui.get_color_u32(imgui.ImVec4(*WINDOW_BACKGROUND)))
NEW_AXIS = "new pose-space axis from this joint"  # the Skeleton section's tree node (open_sections opens it)


def spinner_text(state: ViewerState) -> str:
    """One line describing the worker's job: spinner, what, elapsed seconds, progress if known."""
    if not state.jobs:
        return ""
    job = state.jobs[0]
    spin = SPINNER[int(time.perf_counter() * 8) % len(SPINNER)]
    frac = f" {100 * job.progress:.0f}%" if job.progress is not None else ""
    more = f" (+{len(state.jobs) - 1} queued)" if len(state.jobs) > 1 else ""
    return f"{spin} {job.what}... {job.elapsed:.1f} s{frac}{more}"


# ============================================================== left column
def controls_panel(state: ViewerState) -> None:
    floating_background()
    if state.base_rig.pose_space is not None and state.axes:
        if _header(state, "Pose", default_open=True):
            pose_section(state)
        if state.base_rig.example_names and _header(state, "Examples", default_open=True):
            examples_section(state)
    if _header(state, "Compare", default_open=True):
        compare_section(state)
    if state.base_rig.pose_space is not None and _header(state, "Tune solver", default_open=True):
        tune_section(state)
    if state.base_rig.scene.animations and _header(state, "Animation", default_open=True):
        animation_section(state)
    if len(state.base_rig.geometry.targets) and _header(state, "Keys (morph weights)"):
        weights_section(state)
    if state.base_rig.scene.nodes and _header(state, "Skeleton"):
        skeleton_section(state)
    if state.base_rig.pose_space is not None and state.axes and _header(state, "Sculpt"):
        sculpt_section(state)
    if _header(state, "View", default_open=True):
        view_section(state)


def _header(state: ViewerState, name: str, default_open: bool = False) -> bool:
    """A collapsible section; ``state.open_sections`` / ``state.closed_sections`` open or close it once (scripted
    runs and screenshots); the user's clicks rule after that."""
    if name in state.open_sections:
        imgui.set_next_item_open(True, imgui.Cond_.once)
    elif name in state.closed_sections:
        imgui.set_next_item_open(False, imgui.Cond_.once)
    return imgui.collapsing_header(name, imgui.TreeNodeFlags_.default_open if default_open else 0)


def pose_section(state: ViewerState) -> None:
    shown = state.effective_pose()
    animated = state.animation is not None
    drivers = state.base_rig.pose_space.drivers
    first_of = {d.axes[0].name: d.name for d in drivers if d.axes} if len(drivers) > 1 else {}
    for axis in state.axes:
        if axis.name in first_of:  # a rig of several drivers: its sliders in groups, one per driver
            imgui.separator_text(first_of[axis.name])
        imgui.push_id(axis.name)
        unit = "°" if axis.joint is not None else ""
        driven = animated and axis.joint is not None
        imgui.set_next_item_width(max(60.0, imgui.get_content_region_avail().x - _label_room(state)))
        if driven:
            imgui.begin_disabled()
        fmt = "%.1f" + unit if axis.joint is not None else "%.2f"
        changed, value = imgui.slider_float(axis.name, float(shown.get(axis.name, axis.default)), axis.min, axis.max,
                                            fmt)
        if changed:
            state.set_axis(axis.name, value)
        if driven:
            imgui.end_disabled()
            if imgui.is_item_hovered(imgui.HoveredFlags_.allow_when_disabled):
                imgui.set_tooltip("driven by the animation")
        imgui.same_line()
        if imgui.small_button("reset"):
            state.reset_axis(axis.name)
        imgui.pop_id()
    if imgui.button("Reset pose"):
        state.reset_pose()
    imgui.same_line()
    imgui.text_colored(DIM_COLOR, "arrows nudge, shift ×10")
    pad = state.pad_axes()
    if pad is not None:
        pose_pad(state, pad)


def _label_room(state: ViewerState) -> float:
    """Width the slider labels and the reset button need to the right of the pose sliders."""
    style = imgui.get_style()
    longest = max(imgui.calc_text_size(a.name).x for a in state.axes)
    return longest + imgui.calc_text_size("reset").x + 4 * style.item_spacing.x + 2 * style.frame_padding.x


def _hovered_example(names, xs, ys):
    """The example nearest the mouse while it hovers the pad (within a few marker radii), else none."""
    if not implot.is_plot_hovered():
        return [], [], []
    mouse = imgui.get_mouse_pos()
    pixels = [implot.plot_to_pixels(x, y) for x, y in zip(xs, ys)]
    d = [(p.x - mouse.x) ** 2 + (p.y - mouse.y) ** 2 for p in pixels]
    k = int(np.argmin(d))
    if d[k] > (4 * PAD_MARKER_RADIUS) ** 2:
        return [], [], []
    return [names[k]], [xs[k]], [ys[k]]


def pose_pad(state: ViewerState, pad: tuple[str, str]) -> None:
    """A 2-D pad over two abstract axes: drag the yellow point; examples are labelled blue markers (with many
    examples, the one under the mouse)."""
    ax, ay = (state.base_rig.pose_space.axis(n) for n in pad)
    side = min(imgui.get_content_region_avail().x, 280.0)
    if implot.begin_plot("##pad", imgui.ImVec2(side, side), implot.Flags_.no_legend | implot.Flags_.no_menus):
        implot.setup_axes(ax.name, ay.name)
        implot.setup_axes_limits(ax.min, ax.max, ay.min, ay.max, imgui.Cond_.always)
        names, xs, ys = [], [], []
        for e in state.pad_examples(pad):
            p = state.base_rig.example_pose(e.name)
            names.append(e.name)
            xs.append(p[ax.name])
            ys.append(p[ay.name])
        if names:
            spec = implot.Spec(marker=implot.Marker_.circle, marker_size=PAD_MARKER_RADIUS, fill_color=EXAMPLE_COLOR,
                               line_color=EXAMPLE_COLOR)
            implot.plot_scatter("examples", np.asarray(xs, float), np.asarray(ys, float), spec)
            if len(names) > PAD_LABEL_LIMIT:  # too many to label legibly: name the one under the mouse
                names, xs, ys = _hovered_example(names, xs, ys)
            markers = [implot.plot_to_pixels(x, y) for x, y in zip(xs, ys)]
            sizes = [(imgui.calc_text_size(n).x + 2, imgui.calc_text_size(n).y) for n in names]
            pos, size = implot.get_plot_pos(), implot.get_plot_size()
            offsets = label_offsets(sizes, [(m.x, m.y) for m in markers],
                                    bounds=(pos.x, pos.y, pos.x + size.x, pos.y + size.y))
            for n, x, y, offset in zip(names, xs, ys, offsets):
                implot.plot_text(n, x, y, imgui.ImVec2(*offset))
        shown = state.effective_pose()
        changed, x, y, *_ = implot.drag_point(0, float(shown[ax.name]), float(shown[ay.name]), CURRENT_COLOR, 7)
        if changed:
            state.set_axis(ax.name, x)
            state.set_axis(ay.name, y)
        implot.end_plot()


def label_offsets(sizes: list[tuple[float, float]], markers: list[tuple[float, float]],
                  marker_radius: float = PAD_MARKER_RADIUS,
                  bounds: tuple[float, float, float, float] | None = None) -> list[tuple[float, float]]:
    """Pixel offsets of label centres from their markers so that labels neither overlap each other nor cover a marker.

    Each label tries above, below, right and left of its marker in turn and takes the first free place (the
    least covered one when none is free).

    Parameters
    ----------
    sizes : list of (width, height)
        Each label's text size in pixels.
    markers : list of (x, y)
        Each label's marker in pixels (y down).
    bounds : (x0, y0, x1, y1), optional
        The plot area; a place that sticks out of it counts as covered.
    """
    placed: list[tuple[float, float, float, float]] = []  # x0, y0, x1, y1 of the labels already placed
    out = []

    def overlap(a, b):
        return max(0.0, min(a[2], b[2]) - max(a[0], b[0])) * max(0.0, min(a[3], b[3]) - max(a[1], b[1]))

    r = marker_radius
    for (w, h), (mx, my) in zip(sizes, markers):
        gap = r + 3
        candidates = [(0.0, -(gap + h / 2)), (0.0, gap + h / 2), (gap + w / 2, 0.0), (-(gap + w / 2), 0.0)]
        best, best_cost = candidates[0], None
        for dx, dy in candidates:
            rect = (mx + dx - w / 2, my + dy - h / 2, mx + dx + w / 2, my + dy + h / 2)
            cost = sum(overlap(rect, q) for q in placed)
            cost += sum(overlap(rect, (px - r, py - r, px + r, py + r)) for px, py in markers)
            if bounds is not None:  # the part of the label that would fall outside the plot
                cost += (rect[2] - rect[0]) * (rect[3] - rect[1]) - overlap(rect, bounds)
            if best_cost is None or cost < best_cost:
                best, best_cost = (dx, dy), cost
            if cost == 0:
                break
        dx, dy = best
        placed.append((mx + dx - w / 2, my + dy - h / 2, mx + dx + w / 2, my + dy + h / 2))
        out.append(best)
    return out


def _signed(v: float) -> str:
    """``+0.42``; values that round to zero print as ``+0.00`` (never ``-0.00``)."""
    return f"{v if abs(v) >= 0.005 else 0.0:+.2f}"


def examples_section(state: ViewerState) -> None:
    acts = state.activations()
    for i, name in enumerate(state.base_rig.example_names):
        label = f"{i + 1}  {name}" if i < 9 else f"   {name}"
        if imgui.button(f"go##{name}"):
            state.go_to_example(name)
        imgui.same_line()
        sc = state.sculpting
        if sc.confirm_remove == name:  # a second click removes: the example's sculpt leaves the file
            if imgui.small_button(f"remove it##{name}"):
                sc.confirm_remove = None
                sc.remove_example(name)
            imgui.same_line()
            if imgui.small_button(f"keep##{name}"):
                sc.confirm_remove = None
        elif imgui.small_button(f"x##{name}"):
            sc.confirm_remove = name
        if imgui.is_item_hovered():
            imgui.set_tooltip("remove this example and its morph target from the file (psd example remove)")
        imgui.same_line()
        a = acts.get(name)
        imgui.text(label + (f"   ({_signed(a)})" if a is not None else ""))
    imgui.text_colored(DIM_COLOR, "keys 1-9 go to an example")


def compare_section(state: ViewerState) -> None:
    modes = state.available_modes()
    labels = [MODES[m].label for m in modes]
    changed, i = imgui.combo("mode", modes.index(state.mode), labels)
    if changed:
        state.set_mode(modes[i])
    changed, on = imgui.checkbox("split view", state.split)
    if changed:
        state.set_split(on)
    if state.split:
        imgui.same_line()
        imgui.set_next_item_width(-1)
        changed, j = imgui.combo("##left", modes.index(state.compare_mode), labels)
        if changed:
            state.set_compare_mode(modes[j])
        imgui.text_colored(DIM_COLOR, f"left: {MODES[state.compare_mode].label}   "
                                      f"right: {MODES[state.mode].label}")


_scratch: dict[str, float] = {}  # slider values while dragging, applied on release (one re-solve per edit)


def _released_slider(label: str, value: float, lo: float, hi: float, fmt: str, flags: int = 0) -> float | None:
    """A slider that shows the dragged value but returns it only when released (None meanwhile)."""
    shown = _scratch.get(label, value)
    _changed, shown = imgui.slider_float(label, shown, lo, hi, fmt, flags)
    if imgui.is_item_active():
        _scratch[label] = shown
        return None
    _scratch.pop(label, None)
    return shown if imgui.is_item_deactivated_after_edit() else None


def tune_section(state: ViewerState) -> None:
    drivers = [d.name for d in state.base_rig.pose_space.drivers]
    if len(drivers) > 1:  # each driver is tuned on its own
        changed, k = imgui.combo("driver", state.tune_driver, drivers)
        if changed:
            state.set_tune_driver(drivers[k])
    s = state.solver
    if MODES[state.mode].key == "shepard":
        power = _released_slider("power", float(s.power), 0.5, 8.0, "%.2f")
        if power is not None:
            state.set_solver(power=power)
    kernels = list(KERNEL_NAMES)
    changed, k = imgui.combo("kernel", kernels.index(s.kernel), kernels)
    if changed:
        state.set_solver(kernel=kernels[k])
    auto = s.sigma == "auto"
    if not KERNELS[s.kernel].shaped:  # linear, cubic, thin plate: no width to tune
        imgui.text_colored(DIM_COLOR, f"the {s.kernel} kernel has no width (sigma)")
    else:
        changed, auto_new = imgui.checkbox("auto sigma (LOO)", auto)
        if changed:
            resolved = state.diagnostics().get("sigma", 0.5)
            state.set_solver(sigma="auto" if auto_new else float(resolved))
    if not auto and KERNELS[s.kernel].shaped:
        imgui.same_line()
        imgui.set_next_item_width(-1)
        sigma = _released_slider("##sigma", float(s.sigma), *SIGMA_SLIDER_RANGE, "sigma %.3f", imgui.SliderFlags_.logarithmic)
        if sigma is not None:
            state.set_solver(sigma=sigma)
    lam = _released_slider("smoothing", float(s.smoothing), 0.0, SMOOTHING_MAX, "%.4g",
                           imgui.SliderFlags_.logarithmic)
    if lam is not None:
        state.set_solver(smoothing=lam)
    changed, d = imgui.combo("polynomial", POLYNOMIAL_DEGREES.index(s.polynomial), list(POLYNOMIAL_NAMES))
    if changed:
        state.set_solver(polynomial=POLYNOMIAL_DEGREES[d])
    text = spinner_text(state)
    if text:
        job = state.jobs[0]
        if job.progress is not None:
            imgui.progress_bar(job.progress, imgui.ImVec2(-1, 0), text)
        else:
            imgui.text_colored(WARN_COLOR, text)


def animation_section(state: ViewerState) -> None:
    names = ["(none: sliders)"] + state.animation_names()
    current = 0 if state.animation is None else state.animation + 1
    changed, i = imgui.combo("clip", current, names)
    if changed:
        state.set_animation(None if i == 0 else i - 1)
    if state.animation is None:
        return
    if imgui.button("Pause" if state.playing else "Play"):
        state.play(not state.playing)
    imgui.same_line()
    imgui.set_next_item_width(-1)
    d = state.animation_duration()
    changed, t = imgui.slider_float("##time", float(state.time), 0.0, max(d, 1e-6), "%.2f s")
    if changed:
        state.play(False)
        state.set_time(t)
    changed, speed = imgui.slider_float("speed", float(state.speed), 0.0, 4.0, "%.2f×")
    if changed:
        state.set_speed(speed)


def weights_section(state: ViewerState) -> None:
    g = state.base_rig.geometry
    if not (MODES[state.mode].kind == "blend" or (state.split and MODES[state.compare_mode].kind == "blend")):
        if "blend" in state.available_modes():
            if imgui.button("show keys (blend mode)"):
                state.set_mode("blend")
        else:
            imgui.text_colored(DIM_COLOR, "this rig's targets are pose-space correctives (Examples panel)")
            return
    weights = state.blend_weights if state.blend_weights is not None else list(state.base_rig.morph_weights())
    if imgui.button("use the file's weights"):
        state.use_file_weights()
    for i in range(len(g.targets)):
        name = g.target_names[i] if i < len(g.target_names) and g.target_names[i] else f"target {i}"
        value = float(weights[i]) if i < len(weights) else 0.0
        changed, v = imgui.slider_float(f"{name}##w{i}", value, 0.0, 1.0, "%.2f")
        if changed:
            state.set_blend_weight(i, v)


def skeleton_section(state: ViewerState) -> None:
    """The node tree; the selected joint gets three rotation sliders (degrees about its local X, Y, Z on top of
    its rest rotation, X applied first: psd --joint)."""
    imgui.begin_child("##skeleton", imgui.ImVec2(0, 160), imgui.ChildFlags_.borders)
    skin_joints = {j for skin in state.base_rig.scene.skins for j in skin.joints}
    for index, depth, name in state.joint_tree():
        imgui.indent(12 * depth + 1)
        moved = "*" if index in state.joint_rotations else ""
        label = f"{name}{moved}" + ("" if index in skin_joints else "  (node)")
        if imgui.selectable(f"{label}##n{index}", state.selected_joint == index)[0]:
            state.select_joint(index)
            state.joint_scroll = False  # clicked: it is in view already
        if state.joint_scroll and state.selected_joint == index:
            imgui.set_scroll_here_y(0.5)  # selected by a script or a key: bring it into view
            state.joint_scroll = False
        imgui.unindent(12 * depth + 1)
    imgui.end_child()
    j = state.selected_joint
    if j is None:
        imgui.text_colored(DIM_COLOR, "select a joint to rotate it")
    else:
        driver = state.axis_driving(j)
        if driver is not None:
            imgui.text_colored(DIM_COLOR, f"driven by axis {driver!r}: use its Pose slider")
        else:
            imgui.text(f"{state.base_rig.scene.nodes[j].name or f'node {j}'} (node {j}): degrees about its local axes")
            angles = list(state.joint_rotations.get(j, (0.0, 0.0, 0.0)))
            for k, axis in enumerate("XYZ"):
                changed, v = imgui.slider_float(f"{axis}##j{j}", float(angles[k]), -180.0, 180.0, "%.1f°")
                if changed:
                    angles[k] = v
                    state.set_joint_rotation(j, angles)
            if imgui.is_item_hovered():
                imgui.set_tooltip("degrees about the joint's local axes on top of its rest rotation, X applied "
                                  "first (psd --joint NAME=RX,RY,RZ)")
            _new_axis(state, j)
    if state.joint_rotations:
        if imgui.button("reset joints"):
            state.reset_joints()
        imgui.same_line()
        imgui.text_colored(DIM_COLOR, "--joint " + " --joint ".join(
            f"{state.base_rig.scene.nodes[i].name or i}={','.join(f'{x:g}' for x in a)}"
            for i, a in state.joint_rotations.items()))


def _new_axis(state: ViewerState, joint: int) -> None:
    """A pose-space axis that turns the selected joint about one of its local axes (psd axis add --joint)."""
    sc = state.sculpting
    if NEW_AXIS in state.open_sections:
        imgui.set_next_item_open(True, imgui.Cond_.once)
    if imgui.tree_node(NEW_AXIS):
        if imgui.small_button("from the sliders"):
            sc.suggest_axis(joint)
        imgui.set_next_item_width(-90)
        _, sc.axis_name = imgui.input_text("axis name", sc.axis_name)
        imgui.set_next_item_width(-90)
        _, sc.axis_local = imgui.combo("about", sc.axis_local, ["local X", "local Y", "local Z"])
        imgui.set_next_item_width(-90)
        _, rng = imgui.input_float2("min, max", list(sc.axis_range), "%.1f")
        sc.axis_range = (float(rng[0]), float(rng[1]))
        if imgui.button("Add axis"):
            sc.add_joint_axis(joint, sc.axis_name, sc.axis_local, *sc.axis_range)
        imgui.tree_pop()


def sculpt_section(state: ViewerState) -> None:
    """Export the posed mesh, add an example at this pose from a sculpt file, and the live links."""
    sc = state.sculpting
    if not sc.obj_path:
        sc.obj_path = sc.default_obj_path()
    imgui.set_next_item_width(-90)
    _, sc.obj_path = imgui.input_text("##obj", sc.obj_path)
    imgui.same_line()
    if imgui.button("Export OBJ"):
        sc.export_obj(sc.obj_path)
    if imgui.is_item_hovered():
        imgui.set_tooltip("the mesh as shown, vertices in the mesh's order (psd pose --obj): sculpt on it")
    imgui.separator()
    imgui.set_next_item_width(-90)
    _, sc.example_name = imgui.input_text("name", sc.example_name)
    imgui.set_next_item_width(-90)
    _, sc.sculpt_path = imgui.input_text("sculpt file", sc.sculpt_path)
    imgui.set_next_item_width(-90)
    _, sc.space = imgui.combo("space", sc.space, ["posed (as seen)", "rest"])
    if imgui.button("Add example at this pose"):
        sc.add_example(sc.example_name, sc.sculpt_path, "posed" if sc.space == 0 else "rest")
    if sc.links:
        imgui.text("live link (re-imported when saved):")
        for link in list(sc.links.values()):
            imgui.push_id(link.example)
            colour = ERROR_COLOR if link.last_error else DIM_COLOR
            imgui.text_colored(colour, f"{link.example} <- {link.sculpt} ({link.imports}x)")
            imgui.same_line()
            if imgui.small_button("unlink"):
                sc.unlink(link.example)
            imgui.pop_id()


def _storage_text(state: ViewerState) -> str:
    p = state.view("main")
    if p is None:
        return ""
    try:
        report = p.rig.storage_report(p.mode.key)
    except Exception:  # noqa: BLE001 — a tooltip must not take the panel down
        return ""
    return report.describe() if report is not None else ""


def view_section(state: ViewerState) -> None:
    changed, v = imgui.checkbox("heat map (H)", state.heatmap)
    if changed:
        state.set_display(heatmap=v)
    imgui.same_line()
    changed, v = imgui.checkbox("wireframe (W)", state.wireframe)
    if changed:
        state.set_display(wireframe=v)
    if state.heatmap:
        auto = state.heatmap_scale is None
        changed, a = imgui.checkbox("auto scale", auto)
        if changed:
            state.set_display(heatmap_scale=None if a else 0.05)
        if not auto:
            imgui.same_line()
            imgui.set_next_item_width(-1)
            changed, sc = imgui.slider_float("##hscale", float(state.heatmap_scale), 1e-4, 1.0, "%.4f",
                                             imgui.SliderFlags_.logarithmic)
            if changed:
                state.set_display(heatmap_scale=sc)
    presets = list(LIGHTING_PRESETS)
    changed, i = imgui.combo("lighting", presets.index(state.lighting), presets)
    if changed:
        state.set_display(lighting=presets[i])
    changed, col = imgui.color_edit3("background", list(state.background), imgui.ColorEditFlags_.no_inputs)
    if changed:
        state.set_display(background=col)
    imgui.same_line()
    changed, v = imgui.checkbox("labels", state.overlay)
    if changed:
        state.set_display(overlay=v)
    if len(state.base_rig.geometry.targets):
        changed, v = imgui.checkbox("half-precision correctives", state.half_precision)
        if changed:
            state.set_half_precision(v)
        if imgui.is_item_hovered():
            report = _storage_text(state)
            imgui.set_tooltip(report or "float16 (RGBA16F) rows: half the memory, error reported in the log")
    if imgui.button("Frame mesh (F)"):
        state.frame_mesh()
    c = state.camera
    imgui.text_colored(DIM_COLOR, f"az {c.azimuth_deg:.0f}°  el {c.elevation_deg:.0f}°  dist {c.distance:.3g}")


# ============================================================== right column
def analysis_panel(state: ViewerState) -> None:
    floating_background()
    p = state.analysis()
    if p is None:
        idle = "no pose space in this file" if state.base_rig.pose_space is None else \
            "no examples yet: add one in the Sculpt section (or psd example add)"
        imgui.text_wrapped(spinner_text(state) or idle)
        return
    diagnostics_section(state)
    activation_bars(state)
    sweep_section(state)


def diagnostics_section(state: ViewerState) -> None:
    d = state.diagnostics()
    if not d:
        return
    imgui.text_wrapped(d["settings"])
    if "condition_number" in d:
        color = ERROR_COLOR if d["ill_conditioned"] else imgui.ImVec4(0.6, 0.9, 0.6, 1.0)
        imgui.text_colored(color, f"condition number {d['condition_number']:.3g}")
        if KERNELS[state.solver.kernel].shaped:
            imgui.same_line()
            by = " (auto, LOO)" if d["sigma_chosen_by_loo"] else ""
            imgui.text(f"sigma = {d['sigma']:.4g}{by}")
        if d.get("loo_error") is not None:
            imgui.text_colored(DIM_COLOR, f"LOO error {d['loo_error']:.3g}   residual {d['relative_residual']:.2g}")
        if d["ill_conditioned"]:
            imgui.text_colored(ERROR_COLOR, "ill-conditioned: raise smoothing or lower sigma")
        if d.get("nearest_pair"):
            a, b, dist = d["nearest_pair"]
            imgui.text_colored(DIM_COLOR, f"closest examples: {a} - {b} ({dist:.3g})")
    for w in d["warnings"]:
        imgui.push_text_wrap_pos(0.0)
        imgui.text_colored(WARN_COLOR, f"{w}")
        imgui.pop_text_wrap_pos()


def activation_bars(state: ViewerState) -> None:
    """Horizontal bars: every example's activation at the shown pose (``Rig.example_activations``)."""
    acts = state.activations()
    state.plotted = dict(acts)
    if not acts:
        return
    names = list(acts)
    values = np.array([acts[n] for n in names], dtype=np.float64)
    positions = np.arange(len(names), dtype=np.float64)
    height = max(PLOT_HEIGHT * 0.7, 28.0 * len(names) + 50)
    if implot.begin_plot("Activations at this pose", imgui.ImVec2(-1, height),
                         implot.Flags_.no_legend | implot.Flags_.no_menus | implot.Flags_.no_mouse_text):
        implot.setup_axes("", "", 0, implot.AxisFlags_.invert)
        lo = min(-0.1, float(values.min()) - 0.05)
        hi = max(1.3, float(values.max()) + 0.3)  # room for the value labels right of the bars
        implot.setup_axis_limits(implot.ImAxis_.x1, lo, hi, imgui.Cond_.always)
        implot.setup_axis_limits(implot.ImAxis_.y1, -0.6, len(names) - 0.4, imgui.Cond_.always)
        implot.setup_axis_ticks(implot.ImAxis_.y1, positions.tolist(), names)
        spec = implot.Spec(flags=implot.BarsFlags_.horizontal, fill_color=EXAMPLE_COLOR, line_color=EXAMPLE_COLOR)
        implot.plot_bars("activation", values, positions, 0.6, spec)  # horizontal: xs are the values
        for y, v in zip(positions, values):
            implot.plot_text(_signed(v), float(max(v, 0.0)), float(y), imgui.ImVec2(22, 0))
        implot.end_plot()


def sweep_section(state: ViewerState) -> None:
    axes = [a.name for a in state.axes]
    if not axes:
        return
    imgui.set_next_item_width(160)
    changed, i = imgui.combo("sweep axis", axes.index(state.sweep_axis) if state.sweep_axis in axes else 0, axes)
    if changed:
        state.set_sweep_axis(axes[i])
    xs, curves = state.sweep()
    if not curves:
        return
    axis = state.base_rig.pose_space.axis(state.sweep_axis)
    if implot.begin_plot("Activation along the sweep", imgui.ImVec2(-1, PLOT_HEIGHT + 40), implot.Flags_.no_menus):
        implot.setup_axes(f"{axis.name}" + (" (°)" if axis.joint is not None else ""), "activation")
        implot.setup_axis_limits(implot.ImAxis_.x1, axis.min, axis.max, imgui.Cond_.always)
        implot.setup_legend(implot.Location_.north_east)
        implot.setup_axis_limits(implot.ImAxis_.y1, min(-0.2, min(float(c.min()) for c in curves.values())),
                                 max(1.2, max(float(c.max()) for c in curves.values())) + 0.12 * len(curves),
                                 imgui.Cond_.always)  # headroom above the curves for the legend
        for name, ys in curves.items():
            implot.plot_line(name, xs, ys, implot.Spec(line_weight=2.0))
        x = float(state.effective_pose()[axis.name])
        changed, x, *_ = implot.drag_line_x(1, x, CURRENT_COLOR, 1.5)
        if changed and not (state.animation is not None and axis.joint is not None):
            state.set_axis(axis.name, x)
        implot.end_plot()


def log_panel(state: ViewerState) -> None:
    floating_background()
    if state.error:
        imgui.push_text_wrap_pos(0.0)
        imgui.text_colored(ERROR_COLOR, state.error)
        imgui.pop_text_wrap_pos()
        if imgui.small_button("dismiss (Esc)"):
            state.error = None
        imgui.separator()
    colors = {"info": DIM_COLOR, "warning": WARN_COLOR, "error": ERROR_COLOR}
    imgui.begin_child("##log")
    for level, text in state.messages[-100:]:
        imgui.push_text_wrap_pos(0.0)
        imgui.text_colored(colors.get(level, DIM_COLOR), text)
        imgui.pop_text_wrap_pos()
    if imgui.get_scroll_y() >= imgui.get_scroll_max_y() - 4:
        imgui.set_scroll_here_y(1.0)
    imgui.end_child()
