//! `BoxGrid`: a uniform grid over axis-aligned boxes, so that "which map elements come near
//! this point or box" costs what is near rather than what is on the map.

/// An axis-aligned box `[x_min, y_min, x_max, y_max]`.
pub type Aabb = [f64; 4];

/// The box of `points`, ignoring non-finite coordinates' NaNs as `f64::min`/`max` do; empty
/// (`[inf, inf, -inf, -inf]`, overlapping nothing) without points.
pub fn aabb_of(points: impl IntoIterator<Item = [f64; 2]>) -> Aabb {
    let mut b = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for p in points {
        b[0] = b[0].min(p[0]);
        b[1] = b[1].min(p[1]);
        b[2] = b[2].max(p[0]);
        b[3] = b[3].max(p[1]);
    }
    b
}

/// Whether two closed boxes overlap.
pub fn aabb_overlap(a: &Aabb, b: &Aabb) -> bool {
    a[0] <= b[2] && b[0] <= a[2] && a[1] <= b[3] && b[1] <= a[3]
}

/// Queries widen their box by this much, so that a box the caller's own test (done in other
/// floating-point steps) would accept is never left out: the grid returns candidates, the
/// caller decides.
const SLACK_M: f64 = 1e-3;
/// The grid grows its cells rather than exceed this many.
const MAX_CELLS: usize = 1 << 22;
/// A box spanning more cells than this is kept on a list tested by every query instead.
const MAX_ITEM_CELLS: usize = 4096;

/// A uniform grid over the boxes of a list of items (lanes, crosswalks, kerbs). Built once per
/// map; [`BoxGrid::query`] returns, in ascending order, every item whose box overlaps a query
/// box (and possibly a few more within [`SLACK_M`]), so callers that scan "every item in
/// order" can scan these instead and get the same answer.
#[derive(Debug, Clone, Default)]
pub struct BoxGrid {
    boxes: Vec<Aabb>,
    origin: [f64; 2],
    cell_m: f64,
    nx: usize,
    ny: usize,
    /// Cell `c` lists `items[starts[c]..starts[c + 1]]`.
    starts: Vec<u32>,
    items: Vec<u32>,
    /// Items with an unbounded box or one too big for the cells, tested by every query.
    overflow: Vec<u32>,
}

impl BoxGrid {
    /// Indexes `boxes` (item `i` has box `boxes[i]`) in cells of about `cell_m` metres.
    pub fn new(boxes: Vec<Aabb>, cell_m: f64) -> Self {
        let finite = |b: &Aabb| b.iter().all(|v| v.is_finite()) && b[0] <= b[2] && b[1] <= b[3];
        let empty = |b: &Aabb| !(b[0] <= b[2] && b[1] <= b[3]);
        let mut extent = aabb_of(
            boxes
                .iter()
                .filter(|b| finite(b))
                .flat_map(|b| [[b[0], b[1]], [b[2], b[3]]]),
        );
        let mut grid = BoxGrid {
            cell_m: if cell_m.is_finite() && cell_m > 0.0 {
                cell_m
            } else {
                25.0
            },
            ..BoxGrid::default()
        };
        if !finite(&extent) {
            // nothing finite to grid: every item is on the overflow list
            extent = [0.0, 0.0, 0.0, 0.0];
        }
        let (w, h) = (extent[2] - extent[0], extent[3] - extent[1]);
        while ((w / grid.cell_m).floor() + 1.0) * ((h / grid.cell_m).floor() + 1.0)
            > MAX_CELLS as f64
        {
            grid.cell_m *= 2.0;
        }
        grid.origin = [extent[0], extent[1]];
        grid.nx = (w / grid.cell_m).floor() as usize + 1;
        grid.ny = (h / grid.cell_m).floor() as usize + 1;
        let n_cells = grid.nx * grid.ny;
        // counting pass, then fill (compressed rows: two vectors instead of one per cell)
        let mut spans: Vec<Option<(usize, usize, usize, usize)>> = Vec::with_capacity(boxes.len());
        let mut counts = vec![0u32; n_cells + 1];
        for (i, b) in boxes.iter().enumerate() {
            if empty(b) {
                spans.push(None);
                continue;
            }
            let span = if finite(b) { grid.cells_of(b) } else { None };
            match span {
                Some((x0, x1, y0, y1)) if (x1 - x0 + 1) * (y1 - y0 + 1) <= MAX_ITEM_CELLS => {
                    for cy in y0..=y1 {
                        for cx in x0..=x1 {
                            counts[cy * grid.nx + cx + 1] += 1;
                        }
                    }
                    spans.push(span);
                }
                _ => {
                    grid.overflow.push(i as u32);
                    spans.push(None);
                }
            }
        }
        for c in 0..n_cells {
            counts[c + 1] += counts[c];
        }
        let mut fill = counts.clone();
        grid.items = vec![0; counts[n_cells] as usize];
        for (i, span) in spans.iter().enumerate() {
            let Some((x0, x1, y0, y1)) = *span else {
                continue;
            };
            for cy in y0..=y1 {
                for cx in x0..=x1 {
                    let c = cy * grid.nx + cx;
                    grid.items[fill[c] as usize] = i as u32;
                    fill[c] += 1;
                }
            }
        }
        grid.starts = counts;
        grid.boxes = boxes;
        grid
    }

    /// Items indexed.
    pub fn len(&self) -> usize {
        self.boxes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.boxes.is_empty()
    }

    /// Item `i`'s box.
    pub fn aabb(&self, i: usize) -> Aabb {
        self.boxes[i]
    }

    /// The clamped cell range `(x0, x1, y0, y1)` a box covers; `None` off the grid or for a
    /// box with NaN.
    fn cells_of(&self, b: &Aabb) -> Option<(usize, usize, usize, usize)> {
        let axis = |lo: f64, hi: f64, origin: f64, n: usize| {
            let a = ((lo - origin) / self.cell_m).floor();
            let b = ((hi - origin) / self.cell_m).floor();
            let last = (n - 1) as f64;
            if a.is_nan() || b.is_nan() || a > b || b < 0.0 || a > last {
                return None;
            }
            Some((a.max(0.0) as usize, b.min(last) as usize))
        };
        let (x0, x1) = axis(b[0], b[2], self.origin[0], self.nx)?;
        let (y0, y1) = axis(b[1], b[3], self.origin[1], self.ny)?;
        Some((x0, x1, y0, y1))
    }

    /// Items whose (non-empty) box overlaps `query`, ascending, each once, into `out` (cleared
    /// first).
    pub fn query(&self, query: Aabb, out: &mut Vec<usize>) {
        out.clear();
        let q = [
            query[0] - SLACK_M,
            query[1] - SLACK_M,
            query[2] + SLACK_M,
            query[3] + SLACK_M,
        ];
        if let Some((x0, x1, y0, y1)) = self.cells_of(&q) {
            if (x1 - x0 + 1) * (y1 - y0 + 1) > self.boxes.len() {
                // a query wider than the map: testing every box is cheaper than the cells
                out.extend((0..self.boxes.len()).filter(|&i| {
                    let b = &self.boxes[i];
                    b[0] <= b[2] && b[1] <= b[3] && aabb_overlap(b, &q)
                }));
                return;
            }
            for cy in y0..=y1 {
                let row = cy * self.nx;
                let (a, b) = (self.starts[row + x0], self.starts[row + x1 + 1]);
                out.extend(
                    self.items[a as usize..b as usize]
                        .iter()
                        .map(|&i| i as usize)
                        .filter(|&i| aabb_overlap(&self.boxes[i], &q)),
                );
            }
        }
        out.extend(
            self.overflow
                .iter()
                .map(|&i| i as usize)
                .filter(|&i| aabb_overlap(&self.boxes[i], &q)),
        );
        out.sort_unstable();
        out.dedup();
    }

    /// The items a point query must test, without allocating: those listed in the cell holding
    /// `p` (ascending), then the overflow list (ascending). Every item whose box contains `p`
    /// is among them, once; callers test the box or the shape themselves.
    pub fn at(&self, p: [f64; 2]) -> impl Iterator<Item = usize> + '_ {
        self.listed_near(p, 0.0)
    }

    /// The items listed in the cells that the square of half-side `radius_m` around `p`
    /// covers, then the overflow list, without allocating (for tests that stop at the first
    /// hit). Every item whose box comes into the square is among them; one spanning several of
    /// those cells comes once per cell, and boxes are not tested.
    pub fn listed_near(&self, p: [f64; 2], radius_m: f64) -> impl Iterator<Item = usize> + '_ {
        let r = radius_m.max(0.0);
        let span = if self.starts.is_empty() {
            None
        } else {
            self.cells_of(&[p[0] - r, p[1] - r, p[0] + r, p[1] + r])
        };
        span.into_iter()
            .flat_map(move |(x0, x1, y0, y1)| {
                (y0..=y1).flat_map(move |cy| {
                    let row = cy * self.nx;
                    let (a, b) = (self.starts[row + x0], self.starts[row + x1 + 1]);
                    self.items[a as usize..b as usize].iter()
                })
            })
            .chain(self.overflow.iter())
            .map(|&i| i as usize)
    }

    /// Items whose box comes within `radius_m` of `p` on each axis (a square around `p`).
    pub fn query_near(&self, p: [f64; 2], radius_m: f64, out: &mut Vec<usize>) {
        self.query(
            [
                p[0] - radius_m,
                p[1] - radius_m,
                p[0] + radius_m,
                p[1] + radius_m,
            ],
            out,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small deterministic generator (no test dependency for it).
    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn a_point_lists_every_box_holding_it() {
        let mut seed = 11;
        let mut boxes: Vec<Aabb> = (0..400)
            .map(|_| {
                let (x, y) = (lcg(&mut seed) * 600.0 - 300.0, lcg(&mut seed) * 400.0);
                let (w, h) = (lcg(&mut seed) * 80.0, lcg(&mut seed) * 25.0);
                [x, y, x + w, y + h]
            })
            .collect();
        boxes.push([f64::NEG_INFINITY, 0.0, 0.0, 1.0]);
        boxes.push([-1e6, -1e6, 1e6, 1e6]);
        let grid = BoxGrid::new(boxes.clone(), 10.0);
        for _ in 0..2000 {
            let p = [
                lcg(&mut seed) * 800.0 - 400.0,
                lcg(&mut seed) * 600.0 - 100.0,
            ];
            let listed: Vec<usize> = grid.at(p).collect();
            let holding = (0..boxes.len()).filter(|&i| {
                let b = &boxes[i];
                b[0] <= p[0] && p[0] <= b[2] && b[1] <= p[1] && p[1] <= b[3]
            });
            for i in holding {
                assert!(listed.contains(&i), "box {i} holds {p:?} but is not listed");
            }
            // no item twice
            let mut sorted = listed.clone();
            sorted.sort_unstable();
            sorted.dedup();
            assert_eq!(sorted.len(), listed.len());
        }
        // and a square around it every box coming into it
        for _ in 0..500 {
            let p = [
                lcg(&mut seed) * 800.0 - 400.0,
                lcg(&mut seed) * 600.0 - 100.0,
            ];
            let r = lcg(&mut seed) * 30.0;
            let listed: Vec<usize> = grid.listed_near(p, r).collect();
            let q = [p[0] - r, p[1] - r, p[0] + r, p[1] + r];
            for i in (0..boxes.len()).filter(|&i| aabb_overlap(&boxes[i], &q)) {
                assert!(listed.contains(&i), "box {i} comes within {r} m of {p:?}");
            }
        }
        // an empty grid lists nothing
        assert_eq!(BoxGrid::new(Vec::new(), 10.0).at([0.0, 0.0]).count(), 0);
    }

    #[test]
    fn query_returns_exactly_the_overlapping_boxes_in_order() {
        let mut seed = 7;
        let mut boxes: Vec<Aabb> = (0..500)
            .map(|_| {
                let (x, y) = (lcg(&mut seed) * 1000.0 - 500.0, lcg(&mut seed) * 800.0);
                let (w, h) = (lcg(&mut seed) * 120.0, lcg(&mut seed) * 30.0);
                [x, y, x + w, y + h]
            })
            .collect();
        // an empty box, an unbounded one and a huge one
        boxes.push(aabb_of(std::iter::empty()));
        boxes.push([f64::NEG_INFINITY, 0.0, 0.0, 1.0]);
        boxes.push([-1e6, -1e6, 1e6, 1e6]);
        let grid = BoxGrid::new(boxes.clone(), 10.0);
        let mut out = Vec::new();
        for _ in 0..300 {
            let (x, y) = (
                lcg(&mut seed) * 1400.0 - 700.0,
                lcg(&mut seed) * 1000.0 - 100.0,
            );
            let r = lcg(&mut seed) * 60.0;
            let q = [x - r, y - r, x + r, y + r];
            grid.query(q, &mut out);
            let wide = [
                q[0] - SLACK_M,
                q[1] - SLACK_M,
                q[2] + SLACK_M,
                q[3] + SLACK_M,
            ];
            let expected: Vec<usize> = (0..boxes.len())
                .filter(|&i| i != boxes.len() - 3 && aabb_overlap(&boxes[i], &wide))
                .collect();
            assert_eq!(out, expected, "query {q:?}");
            assert!(
                out.contains(&(boxes.len() - 1)),
                "the huge box overlaps everything"
            );
            assert!(
                !out.contains(&(boxes.len() - 3)),
                "the empty box overlaps nothing"
            );
        }
        grid.query([f64::NAN, 0.0, 1.0, 1.0], &mut out);
        assert!(
            out.iter().all(|&i| i >= 500),
            "a NaN query finds only the overflow boxes"
        );
        grid.query(
            [
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::INFINITY,
            ],
            &mut out,
        );
        assert_eq!(out.len(), boxes.len() - 1, "everything but the empty box");
    }
}
