//! PNG pictures of a simulated run: map, agents, the ego's footprints over time, the plan and
//! the candidates at one step, so a person can see what happened. Each picture carries a title
//! (what the caller says: scenario, planner, score), the snapshot's time, a scale bar and a
//! legend of every colour (an 8 x 8 bitmap font, `font8x8`).

use crate::planner::SimResult;
use crate::world::World;
use kinematics::OrientedBox;
use kinematics::VehicleParams;
use scenario::{AgentType, LaneKind};
use tiny_skia::{
    Color, FillRule, Paint, PathBuilder, Pixmap, PixmapPaint, Rect, Stroke, Transform,
};

/// Why a picture could not be made.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("nothing to draw: the run has no ego states")]
    Empty,
    #[error("image of {0} x {1} pixels cannot be allocated")]
    Size(u32, u32),
    #[error("PNG encoding failed: {0}")]
    Encode(String),
}

/// Picture settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderConfig {
    pub pixels_per_m: f64,
    pub margin_m: f64,
    pub max_side_px: u32,
    /// Seconds between drawn ego footprints.
    pub footprint_every_s: f64,
}

impl Default for RenderConfig {
    fn default() -> Self {
        Self {
            pixels_per_m: 6.0,
            margin_m: 25.0,
            max_side_px: 1800,
            footprint_every_s: 1.0,
        }
    }
}

struct Canvas {
    pixmap: Pixmap,
    x0: f64,
    y1: f64,
    scale: f64,
}

impl Canvas {
    fn px(&self, p: [f64; 2]) -> (f32, f32) {
        (
            ((p[0] - self.x0) * self.scale) as f32,
            ((self.y1 - p[1]) * self.scale) as f32,
        )
    }

    fn path(&self, points: &[[f64; 2]], close: bool) -> Option<tiny_skia::Path> {
        let mut pb = PathBuilder::new();
        let mut it = points
            .iter()
            .filter(|p| p[0].is_finite() && p[1].is_finite());
        let first = it.next()?;
        let (x, y) = self.px(*first);
        pb.move_to(x, y);
        for p in it {
            let (x, y) = self.px(*p);
            pb.line_to(x, y);
        }
        if close {
            pb.close();
        }
        pb.finish()
    }

    fn fill(&mut self, points: &[[f64; 2]], rgba: [u8; 4]) {
        if let Some(path) = self.path(points, true) {
            let mut paint = Paint::default();
            paint.set_color_rgba8(rgba[0], rgba[1], rgba[2], rgba[3]);
            paint.anti_alias = true;
            self.pixmap.fill_path(
                &path,
                &paint,
                FillRule::Winding,
                Transform::identity(),
                None,
            );
        }
    }

    fn line(&mut self, points: &[[f64; 2]], rgba: [u8; 4], width_px: f32, close: bool) {
        if let Some(path) = self.path(points, close) {
            let mut paint = Paint::default();
            paint.set_color_rgba8(rgba[0], rgba[1], rgba[2], rgba[3]);
            paint.anti_alias = true;
            let stroke = Stroke {
                width: width_px,
                ..Stroke::default()
            };
            self.pixmap
                .stroke_path(&path, &paint, &stroke, Transform::identity(), None);
        }
    }

    fn boxed(&mut self, b: &OrientedBox, fill: [u8; 4], outline: [u8; 4]) {
        let c = b.corners();
        self.fill(&c, fill);
        self.line(&c, outline, 1.0, true);
        // A tick on the front edge shows the heading.
        let front = [
            [0.5 * (c[0][0] + c[3][0]), 0.5 * (c[0][1] + c[3][1])],
            [b.center.x_m, b.center.y_m],
        ];
        self.line(&front, outline, 1.0, false);
    }
}

fn agent_color(kind: AgentType) -> [u8; 4] {
    match kind {
        AgentType::Vehicle => [235, 140, 40, 220],
        AgentType::Pedestrian => [200, 40, 160, 230],
        AgentType::Cyclist => [120, 60, 200, 230],
        AgentType::Static | AgentType::Other => [110, 110, 110, 230],
    }
}

/// Draws `result` on `world`'s map with the plan of history index `snapshot` (the first
/// at-fault collision is a good choice; see [`default_snapshot`]), `title` above it (e.g.
/// scenario, planner and score), the snapshot's time, a scale bar and the legend below.
/// Returns PNG bytes.
pub fn render_run(
    world: &World,
    result: &SimResult,
    snapshot: usize,
    params: &VehicleParams,
    cfg: &RenderConfig,
    title: &str,
) -> Result<Vec<u8>, RenderError> {
    let ego = &result.history.ego;
    if ego.is_empty() {
        return Err(RenderError::Empty);
    }
    // Frame: the simulated and the logged ego paths plus a margin.
    let mut bb = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    let mut grow = |p: [f64; 2]| {
        if p[0].is_finite() && p[1].is_finite() {
            bb[0] = bb[0].min(p[0]);
            bb[1] = bb[1].min(p[1]);
            bb[2] = bb[2].max(p[0]);
            bb[3] = bb[3].max(p[1]);
        }
    };
    for e in ego {
        grow([e.pose.x_m, e.pose.y_m]);
    }
    for s in world.ego_log.states.iter().flatten() {
        grow([s.x_m, s.y_m]);
    }
    let (x0, y0, x1, y1) = (
        bb[0] - cfg.margin_m,
        bb[1] - cfg.margin_m,
        bb[2] + cfg.margin_m,
        bb[3] + cfg.margin_m,
    );
    let side_m = (x1 - x0).max(y1 - y0).max(1.0);
    let scale = cfg.pixels_per_m.min(cfg.max_side_px as f64 / side_m);
    let w = ((x1 - x0) * scale).ceil().max(1.0) as u32;
    let h = ((y1 - y0) * scale).ceil().max(1.0) as u32;
    let pixmap = Pixmap::new(w, h).ok_or(RenderError::Size(w, h))?;
    let mut cv = Canvas {
        pixmap,
        x0,
        y1,
        scale,
    };
    cv.pixmap.fill(Color::from_rgba8(248, 248, 245, 255));

    for area in &world.map.road_areas {
        cv.fill(&area.points, [228, 228, 228, 255]);
    }
    for junction in &world.map.junctions {
        cv.fill(&junction.points, [225, 225, 232, 255]);
    }
    for lane in &world.map.lanes {
        let color = match lane.kind {
            LaneKind::Bike => [205, 225, 205, 255],
            _ if lane.is_intersection => [200, 200, 212, 255],
            _ => [212, 212, 212, 255],
        };
        cv.fill(&lane.polygon, color);
    }
    for lane in &world.map.lanes {
        cv.line(&lane.centerline.points, [250, 250, 250, 255], 1.0, false);
    }
    for cw in &world.scenario.crosswalks {
        cv.fill(cw, [240, 230, 170, 200]);
    }
    for edge in &world.map.road_edges {
        cv.line(&edge.points, [40, 40, 40, 255], 1.5, false);
    }
    cv.line(&world.route_line.points, [150, 190, 240, 200], 3.0, false);
    let expert: Vec<[f64; 2]> = world
        .ego_log
        .states
        .iter()
        .flatten()
        .map(|s| [s.x_m, s.y_m])
        .collect();
    cv.line(&expert, [30, 150, 60, 255], 1.5, false);

    let snapshot = snapshot.min(ego.len() - 1);
    // Agent trails up to the snapshot, then their boxes there.
    let mut trails: std::collections::HashMap<usize, Vec<[f64; 2]>> =
        std::collections::HashMap::new();
    for objs in result.history.objects.iter().take(snapshot + 1) {
        for o in objs {
            trails
                .entry(o.track)
                .or_default()
                .push([o.state.x_m, o.state.y_m]);
        }
    }
    for trail in trails.values() {
        cv.line(trail, [235, 140, 40, 120], 1.0, false);
    }
    if let Some(objs) = result.history.objects.get(snapshot) {
        for o in objs {
            let c = agent_color(o.kind);
            cv.boxed(&o.oriented_box(), c, [60, 40, 20, 255]);
        }
    }

    // Ego footprints over time, the snapshot one solid.
    let every = ((cfg.footprint_every_s / world.dt_s).round() as usize).max(1);
    for e in ego.iter().step_by(every) {
        let b = e.footprint(params);
        cv.line(&b.corners(), [40, 80, 200, 150], 1.0, true);
    }
    let ego_path: Vec<[f64; 2]> = ego.iter().map(|e| [e.pose.x_m, e.pose.y_m]).collect();
    cv.line(&ego_path, [40, 80, 200, 255], 2.0, false);
    cv.boxed(
        &ego[snapshot].footprint(params),
        [40, 80, 200, 200],
        [10, 20, 80, 255],
    );

    if let Some((_, plan)) = result.plans.iter().rfind(|(i, _)| *i <= snapshot) {
        for cand in &plan.candidates {
            let pts: Vec<[f64; 2]> = cand.points.iter().map(|p| [p.x_m, p.y_m]).collect();
            cv.line(&pts, [250, 160, 60, 160], 1.0, false);
        }
        let pts: Vec<[f64; 2]> = plan
            .trajectory
            .points
            .iter()
            .map(|p| [p.x_m, p.y_m])
            .collect();
        cv.line(&pts, [220, 30, 30, 255], 2.0, false);
        // the reference line the planner decoded along (learned planners), violet
        if plan.reference.len() >= 2 {
            cv.line(&plan.reference, [140, 60, 200, 200], 1.5, false);
        }
    }
    let time_s = (result.history.start_step + snapshot) as f64 * world.dt_s;
    let info = format!(
        "t = {time_s:.1} s (step {}): plan at that step",
        result.history.start_step + snapshot
    );
    annotate(&cv.pixmap, scale, title, &info)?
        .encode_png()
        .map_err(|e| RenderError::Encode(e.to_string()))
}

/// The title of a run's picture: scenario, scene type, planner and CLS-NR (`score` 0..1).
pub fn render_title(world: &World, planner: &str, score: f64) -> String {
    format!(
        "{} ({}), {planner}, CLS-NR {:.1}",
        world.scenario.id,
        world.scene_type,
        score * 100.0
    )
}

/// What each colour of a picture means, in drawing order.
const LEGEND: [([u8; 4], &str, Swatch); 13] = [
    (
        [40, 80, 200, 255],
        "ego (simulated) and footprints",
        Swatch::Line,
    ),
    ([30, 150, 60, 255], "ego as logged", Swatch::Line),
    ([220, 30, 30, 255], "plan", Swatch::Line),
    ([250, 160, 60, 200], "other candidates", Swatch::Line),
    (
        [140, 60, 200, 220],
        "reference line (learned)",
        Swatch::Line,
    ),
    ([150, 190, 240, 220], "route", Swatch::Line),
    ([235, 140, 40, 220], "vehicle", Swatch::Box),
    ([200, 40, 160, 230], "pedestrian", Swatch::Box),
    ([120, 60, 200, 230], "cyclist", Swatch::Box),
    ([110, 110, 110, 230], "static / other", Swatch::Box),
    ([40, 40, 40, 255], "road edge", Swatch::Line),
    ([240, 230, 170, 255], "crosswalk", Swatch::Box),
    ([200, 200, 212, 255], "junction lane", Swatch::Box),
];

#[derive(Clone, Copy)]
enum Swatch {
    Line,
    Box,
}

/// Text size: each font pixel is this many image pixels.
const TEXT_SCALE: f32 = 2.0;
const GLYPH: f32 = 8.0 * TEXT_SCALE;
const PAD: f32 = 6.0;

fn paint_of(rgba: [u8; 4]) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color_rgba8(rgba[0], rgba[1], rgba[2], rgba[3]);
    p
}

fn rect(pixmap: &mut Pixmap, x: f32, y: f32, w: f32, h: f32, rgba: [u8; 4]) {
    if let Some(r) = Rect::from_xywh(x, y, w, h) {
        pixmap.fill_rect(r, &paint_of(rgba), Transform::identity(), None);
    }
}

/// `text` (ASCII; other characters as '?') with its top-left corner at (x, y); returns the
/// x after it.
fn text(pixmap: &mut Pixmap, x: f32, y: f32, text: &str, rgba: [u8; 4]) -> f32 {
    let mut cx = x;
    for ch in text.chars() {
        let code = if ch.is_ascii() {
            ch as usize
        } else {
            '?' as usize
        };
        let glyph = font8x8::legacy::BASIC_LEGACY[code];
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits >> col & 1 == 1 {
                    rect(
                        pixmap,
                        cx + col as f32 * TEXT_SCALE,
                        y + row as f32 * TEXT_SCALE,
                        TEXT_SCALE,
                        TEXT_SCALE,
                        rgba,
                    );
                }
            }
        }
        cx += GLYPH;
    }
    cx
}

fn text_width(t: &str) -> f32 {
    t.chars().count() as f32 * GLYPH
}

/// The longest of 1, 2, 5 x 10^k metres that is at most a quarter of the map's width.
fn scale_bar_m(width_px: f32, px_per_m: f64) -> f64 {
    let most = (f64::from(width_px) / 4.0 / px_per_m).max(1.0);
    let mut best = 1.0;
    for k in 0..6 {
        for m in [1.0, 2.0, 5.0] {
            let v = m * 10f64.powi(k);
            if v <= most {
                best = v;
            }
        }
    }
    best
}

/// The map picture with the title and time above, the scale bar on it and the legend below.
fn annotate(map: &Pixmap, px_per_m: f64, title: &str, info: &str) -> Result<Pixmap, RenderError> {
    let min_w = text_width(title).max(text_width(info)) + 2.0 * PAD;
    let w = (map.width() as f32).max(min_w.min(1600.0)).ceil();
    // legend entries: swatch, gap, label, gap; wrapped to the width
    let entry_w = |label: &str| 3.0 * GLYPH + text_width(label) + 2.0 * GLYPH;
    let mut rows = 1;
    let mut x = PAD;
    for (_, label, _) in LEGEND {
        if x + entry_w(label) > w - PAD && x > PAD {
            rows += 1;
            x = PAD;
        }
        x += entry_w(label);
    }
    let line_h = GLYPH + PAD;
    let header_h = 2.0 * line_h + PAD;
    let legend_h = rows as f32 * line_h + PAD;
    let h = header_h + map.height() as f32 + legend_h;
    let (wi, hi) = (w as u32, h.ceil() as u32);
    let mut out = Pixmap::new(wi, hi).ok_or(RenderError::Size(wi, hi))?;
    out.fill(Color::from_rgba8(255, 255, 255, 255));
    // the map centred under a title wider than itself
    let mx = ((w - map.width() as f32) / 2.0).floor().max(0.0);
    out.draw_pixmap(
        mx as i32,
        header_h as i32,
        map.as_ref(),
        &PixmapPaint::default(),
        Transform::identity(),
        None,
    );
    let ink = [20, 20, 20, 255];
    text(&mut out, PAD, PAD, title, ink);
    text(&mut out, PAD, PAD + line_h, info, [80, 80, 80, 255]);

    // scale bar at the bottom left of the map
    let bar_m = scale_bar_m(map.width() as f32, px_per_m);
    let bar_px = (bar_m * px_per_m) as f32;
    let by = header_h + map.height() as f32 - PAD - GLYPH - 8.0;
    let label = format!("{bar_m} m");
    let bx = mx + PAD;
    rect(
        &mut out,
        bx,
        by - 2.0,
        bar_px + 3.0 * PAD + text_width(&label),
        GLYPH + 12.0,
        [255, 255, 255, 200],
    );
    rect(&mut out, bx + PAD, by + GLYPH / 2.0, bar_px, 4.0, ink);
    rect(&mut out, bx + PAD, by + 2.0, 2.0, GLYPH, ink);
    rect(&mut out, bx + PAD + bar_px - 2.0, by + 2.0, 2.0, GLYPH, ink);
    text(&mut out, bx + 2.0 * PAD + bar_px, by + 2.0, &label, ink);

    let mut x = PAD;
    let mut y = header_h + map.height() as f32 + PAD;
    for (rgba, label, swatch) in LEGEND {
        if x + entry_w(label) > w - PAD && x > PAD {
            x = PAD;
            y += line_h;
        }
        match swatch {
            Swatch::Line => rect(&mut out, x, y + GLYPH / 2.0 - 2.0, 2.5 * GLYPH, 4.0, rgba),
            Swatch::Box => rect(
                &mut out,
                x + 0.5 * GLYPH,
                y + 2.0,
                1.5 * GLYPH,
                GLYPH - 4.0,
                rgba,
            ),
        }
        text(&mut out, x + 3.0 * GLYPH, y, label, ink);
        x += entry_w(label);
    }
    Ok(out)
}

/// The step worth looking at: the first at-fault collision, else the first collision, else
/// the middle of the run.
pub fn default_snapshot(result: &SimResult, report: &crate::metrics::MetricReport) -> usize {
    report
        .collisions
        .iter()
        .find(|c| c.at_fault)
        .or(report.collisions.first())
        .map(|c| c.index)
        .unwrap_or(result.history.ego.len() / 2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::{SimConfig, simulate};

    #[test]
    fn scale_bars_are_round_and_fit() {
        // 400 px at 6 px/m: at most 16.7 m -> 10 m
        assert_eq!(scale_bar_m(400.0, 6.0), 10.0);
        assert_eq!(scale_bar_m(1800.0, 4.0), 100.0);
        assert_eq!(scale_bar_m(10.0, 6.0), 1.0);
    }

    #[test]
    fn text_draws_ink_where_the_glyph_has_it() {
        let mut p = Pixmap::new(40, 20).expect("pixmap");
        p.fill(Color::from_rgba8(255, 255, 255, 255));
        let end = text(&mut p, 0.0, 0.0, "I", [0, 0, 0, 255]);
        assert_eq!(end, GLYPH);
        let dark = p.pixels().iter().filter(|c| c.red() < 128).count();
        // 'I' in font8x8: 6 rows of 2 pixels plus the bars, times TEXT_SCALE^2
        assert!(dark > 40 && dark < 200, "{dark}");
        assert_eq!(text_width("abc"), 3.0 * GLYPH);
    }
    use crate::planners::PdmClosed;
    use crate::testutil::{agent, two_lane_road};

    #[test]
    fn renders_a_png_of_the_run() {
        let parked: Vec<_> = (0..40).map(|_| (40.0, 0.0, 0.0, 0.0)).collect();
        let world = World::new(two_lane_road(
            40,
            8.0,
            Some(12.0),
            vec![agent("p", AgentType::Vehicle, 4.5, 2.0, &parked)],
        ))
        .expect("world");
        let cfg = SimConfig {
            record_plans: true,
            ..SimConfig::default()
        };
        let result = simulate(&world, &mut PdmClosed::default(), &cfg).expect("sim");
        let png = render_run(
            &world,
            &result,
            20,
            &cfg.params,
            &RenderConfig::default(),
            "two-lane road, pdm_closed, score 0.93",
        )
        .expect("png");
        assert_eq!(&png[1..4], b"PNG");
        // IHDR width and height (big-endian at bytes 16..24): the ego's ~30 m path plus 25 m
        // margins at 6 px/m (wider where the title needs it), the title and time above, the
        // legend below.
        let width = u32::from_be_bytes([png[16], png[17], png[18], png[19]]);
        let height = u32::from_be_bytes([png[20], png[21], png[22], png[23]]);
        assert!(width > 400 && width < 800, "{width}");
        assert!(height > 350 && height < 600, "{height}");
        assert!(matches!(
            render_run(
                &world,
                &Default::default(),
                0,
                &cfg.params,
                &RenderConfig::default(),
                ""
            ),
            Err(RenderError::Empty)
        ));
    }
}
