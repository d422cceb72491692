//! Collision-free paths: a clearance grid over the floor plan, A* between
//! waypoints, constrained smoothing, and a timeline along the path with slow
//! stretches, stops and turns on the spot (`docs/homes.md` §7).

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use crate::scene::Rect;

/// Grid resolution, metres.
pub(crate) const CELL_M: f64 = 0.05;
/// Clearances are capped here: nothing farther matters for planning.
const CLEARANCE_CAP_M: f64 = 2.0;

/// The distance from every cell centre to the nearest obstacle.
pub(crate) struct Grid {
    origin: (f64, f64),
    nx: usize,
    ny: usize,
    clearance: Vec<f32>,
}

impl Grid {
    /// Builds the clearance grid of `footprint` with the given obstacles
    /// (plan rectangles of everything the robot cannot drive through).
    pub(crate) fn new(footprint: &Rect, obstacles: &[Rect]) -> Self {
        let nx = (footprint.width_m() / CELL_M).ceil() as usize + 1;
        let ny = (footprint.depth_m() / CELL_M).ceil() as usize + 1;
        let origin = (footprint.x0_m, footprint.y0_m);
        let mut clearance = vec![0.0f32; nx * ny];
        for j in 0..ny {
            let y = origin.1 + j as f64 * CELL_M;
            for i in 0..nx {
                let x = origin.0 + i as f64 * CELL_M;
                let inside = footprint.contains(x, y);
                let d = if inside {
                    obstacles
                        .iter()
                        .fold(CLEARANCE_CAP_M, |m, r| m.min(r.distance_m(x, y)))
                } else {
                    0.0
                };
                clearance[j * nx + i] = d as f32;
            }
        }
        Self {
            origin,
            nx,
            ny,
            clearance,
        }
    }

    pub(crate) fn point(&self, cell: usize) -> (f64, f64) {
        (
            self.origin.0 + (cell % self.nx) as f64 * CELL_M,
            self.origin.1 + (cell / self.nx) as f64 * CELL_M,
        )
    }

    /// The cell nearest to a point.
    #[cfg(test)]
    pub(crate) fn cell(&self, x: f64, y: f64) -> usize {
        let i = (((x - self.origin.0) / CELL_M).round().max(0.0) as usize).min(self.nx - 1);
        let j = (((y - self.origin.1) / CELL_M).round().max(0.0) as usize).min(self.ny - 1);
        j * self.nx + i
    }

    /// Bilinear clearance at a point, metres.
    pub(crate) fn clearance_at(&self, x: f64, y: f64) -> f64 {
        let gx = ((x - self.origin.0) / CELL_M).clamp(0.0, (self.nx - 1) as f64);
        let gy = ((y - self.origin.1) / CELL_M).clamp(0.0, (self.ny - 1) as f64);
        let i = (gx.floor() as usize).min(self.nx.saturating_sub(2));
        let j = (gy.floor() as usize).min(self.ny.saturating_sub(2));
        let fx = gx - i as f64;
        let fy = gy - j as f64;
        let c = |i: usize, j: usize| self.clearance[j * self.nx + i] as f64;
        let top = c(i, j) + (c(i + 1, j) - c(i, j)) * fx;
        let bottom = c(i, j + 1) + (c(i + 1, j + 1) - c(i, j + 1)) * fx;
        top + (bottom - top) * fy
    }

    /// The free cell (clearance at least `min_clear_m`) inside `region`
    /// nearest to `target`, among the `allowed` cells if given; `None` if
    /// the region has no such cell.
    pub(crate) fn free_cell_near(
        &self,
        region: &Rect,
        target: (f64, f64),
        min_clear_m: f64,
        allowed: Option<&[bool]>,
    ) -> Option<usize> {
        let mut best: Option<(f64, usize)> = None;
        for (cell, &c) in self.clearance.iter().enumerate() {
            if (c as f64) < min_clear_m || allowed.is_some_and(|a| !a[cell]) {
                continue;
            }
            let (x, y) = self.point(cell);
            if !region.contains(x, y) {
                continue;
            }
            let d = (x - target.0).hypot(y - target.1);
            if best.is_none_or(|(bd, _)| d < bd) {
                best = Some((d, cell));
            }
        }
        best.map(|(_, cell)| cell)
    }

    /// Cells reachable from `start` through cells of clearance at least `min_clear_m`.
    pub(crate) fn reachable(&self, start: usize, min_clear_m: f64) -> Vec<bool> {
        let mut seen = vec![false; self.clearance.len()];
        let mut stack = vec![start];
        seen[start] = true;
        while let Some(c) = stack.pop() {
            for n in self.neighbours(c) {
                if !seen[n.0] && self.clearance[n.0] as f64 >= min_clear_m {
                    seen[n.0] = true;
                    stack.push(n.0);
                }
            }
        }
        seen
    }

    fn neighbours(&self, cell: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
        let i = (cell % self.nx) as i64;
        let j = (cell / self.nx) as i64;
        const STEPS: [(i64, i64, f64); 8] = [
            (1, 0, 1.0),
            (-1, 0, 1.0),
            (0, 1, 1.0),
            (0, -1, 1.0),
            (1, 1, std::f64::consts::SQRT_2),
            (1, -1, std::f64::consts::SQRT_2),
            (-1, 1, std::f64::consts::SQRT_2),
            (-1, -1, std::f64::consts::SQRT_2),
        ];
        STEPS.iter().filter_map(move |&(di, dj, len)| {
            let (a, b) = (i + di, j + dj);
            (a >= 0 && b >= 0 && (a as usize) < self.nx && (b as usize) < self.ny)
                .then(|| (b as usize * self.nx + a as usize, len * CELL_M))
        })
    }

    /// A* from `start` to `goal` through cells of clearance at least
    /// `min_clear_m`, preferring the middle of free space (cost grows as
    /// clearance shrinks). Returns the points of the cells on the way.
    pub(crate) fn plan(
        &self,
        start: usize,
        goal: usize,
        min_clear_m: f64,
    ) -> Option<Vec<(f64, f64)>> {
        let n = self.clearance.len();
        let mut cost = vec![f64::INFINITY; n];
        let mut from = vec![usize::MAX; n];
        let mut heap = BinaryHeap::new();
        let (gx, gy) = self.point(goal);
        let h = |c: usize| {
            let (x, y) = self.point(c);
            (x - gx).hypot(y - gy)
        };
        cost[start] = 0.0;
        // Integer keys (micrometres) give a total, platform-independent order.
        let key = |f: f64| (f * 1e6) as u64;
        heap.push(Reverse((key(h(start)), start)));
        while let Some(Reverse((_, c))) = heap.pop() {
            if c == goal {
                let mut cells = vec![goal];
                let mut k = goal;
                while k != start {
                    k = from[k];
                    cells.push(k);
                }
                cells.reverse();
                return Some(cells.into_iter().map(|c| self.point(c)).collect());
            }
            for (nb, len) in self.neighbours(c) {
                let clear = self.clearance[nb] as f64;
                if clear < min_clear_m && nb != goal {
                    continue;
                }
                let step = len * (1.0 + 0.4 / clear.max(0.05));
                let candidate = cost[c] + step;
                if candidate < cost[nb] {
                    cost[nb] = candidate;
                    from[nb] = c;
                    heap.push(Reverse((key(candidate + h(nb)), nb)));
                }
            }
        }
        None
    }
}

/// Smooths a polyline in place by repeated neighbour averaging (a discrete
/// smoothing spline), refusing every move that would bring a point closer
/// than `min_clear_m` to an obstacle. Points flagged in `pinned` stay put.
pub(crate) fn smooth(
    points: &mut [(f64, f64)],
    pinned: &[bool],
    grid: &Grid,
    min_clear_m: f64,
    iterations: usize,
) {
    for _ in 0..iterations {
        for i in 1..points.len().saturating_sub(1) {
            if pinned[i] {
                continue;
            }
            let (a, b, c) = (points[i - 1], points[i], points[i + 1]);
            let target = (0.5 * (a.0 + c.0), 0.5 * (a.1 + c.1));
            let candidate = (b.0 + 0.5 * (target.0 - b.0), b.1 + 0.5 * (target.1 - b.1));
            if grid.clearance_at(candidate.0, candidate.1) >= min_clear_m {
                points[i] = candidate;
            }
        }
    }
}

/// A path with arc lengths, split into legs at its waypoints.
pub(crate) struct Path {
    pub(crate) points: Vec<(f64, f64)>,
    /// Arc length of every point, metres.
    pub(crate) s: Vec<f64>,
    /// Arc lengths of the leg ends (waypoints), increasing; the last is the total length.
    pub(crate) junctions: Vec<f64>,
}

impl Path {
    pub(crate) fn new(points: Vec<(f64, f64)>, junction_points: &[usize]) -> Self {
        let mut s = Vec::with_capacity(points.len());
        let mut acc = 0.0;
        for (i, p) in points.iter().enumerate() {
            if i > 0 {
                let q = points[i - 1];
                acc += (p.0 - q.0).hypot(p.1 - q.1);
            }
            s.push(acc);
        }
        let junctions = junction_points.iter().map(|&i| s[i]).collect();
        Self {
            points,
            s,
            junctions,
        }
    }

    pub(crate) fn length_m(&self) -> f64 {
        self.s.last().copied().unwrap_or(0.0)
    }

    /// The point at arc length `s`.
    pub(crate) fn at(&self, s: f64) -> (f64, f64) {
        let s = s.clamp(0.0, self.length_m());
        let k = self
            .s
            .partition_point(|&x| x < s)
            .clamp(1, self.s.len().max(2) - 1);
        if self.points.len() < 2 {
            return self.points[0];
        }
        let (s0, s1) = (self.s[k - 1], self.s[k]);
        let f = if s1 > s0 { (s - s0) / (s1 - s0) } else { 0.0 };
        let (a, b) = (self.points[k - 1], self.points[k]);
        (a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1))
    }

    /// Direction of travel at `s`, looking `reach` metres back and ahead but
    /// never across a waypoint (where the robot may turn on the spot).
    pub(crate) fn heading_at(&self, s: f64, reach: f64) -> f64 {
        let k = self.junctions.partition_point(|&j| j <= s);
        let lo = if k == 0 { 0.0 } else { self.junctions[k - 1] };
        let hi = self.junctions.get(k).copied().unwrap_or(self.length_m());
        let (mut a, mut b) = ((s - reach).max(lo), (s + reach).min(hi));
        if b - a < 1e-6 {
            // At a leg end: look back along the leg.
            a = (s - reach).max(0.0);
            b = s;
        }
        let (p, q) = (self.at(a), self.at(b));
        (q.1 - p.1).atan2(q.0 - p.0)
    }
}

/// How a mover drives along a path.
pub(crate) struct Motion {
    pub(crate) speed_m_per_s: f64,
    pub(crate) accel_m_per_s2: f64,
    pub(crate) turn_rad_per_s: f64,
}

/// One state of the timeline.
#[derive(Clone, Copy, Debug)]
pub(crate) struct State {
    pub(crate) t_s: f64,
    pub(crate) s_m: f64,
    pub(crate) psi_rad: f64,
}

/// Simulates driving along `path` from time `t0_s`: cruise speed scaled by
/// `slow(s)`, braking into every stop, `stops` (arc length, duration) where
/// the robot waits and turns on the spot to the next leg's heading.
/// Returns states every `dt_s` of simulated time.
pub(crate) fn drive(
    path: &Path,
    motion: &Motion,
    slow: impl Fn(f64) -> f64,
    stops: &[(f64, f64)],
    t0_s: f64,
    dt_s: f64,
) -> Vec<State> {
    let mut states = Vec::new();
    let length = path.length_m();
    let (mut t, mut s, mut v) = (t0_s, 0.0f64, 0.0f64);
    let mut next_stop = 0usize;
    let reach = 0.12;
    states.push(State {
        t_s: t,
        s_m: s,
        psi_rad: path.heading_at(0.0, reach),
    });
    while s < length {
        let stop_at = stops.get(next_stop).map_or(length, |st| st.0.min(length));
        let to_stop = (stop_at - s).max(0.0);
        let target = (motion.speed_m_per_s * slow(s))
            .min((2.0 * motion.accel_m_per_s2 * to_stop).sqrt() + 0.02);
        let dv = motion.accel_m_per_s2 * dt_s;
        v = if target > v {
            (v + dv).min(target)
        } else {
            (v - dv).max(target)
        };
        s += v * dt_s;
        t += dt_s;
        if s >= stop_at {
            s = stop_at;
            // The heading of the last state still lies on the incoming leg.
            let psi_in = states.last().map_or(0.0, |st: &State| st.psi_rad);
            states.push(State {
                t_s: t,
                s_m: s,
                psi_rad: psi_in,
            });
            if let Some(&(_, wait)) = stops.get(next_stop) {
                // Turn on the spot towards the next leg while waiting.
                let psi_out = path.heading_at((s + 2.0 * reach).min(length), reach);
                let turn = dataset::wrap_angle(psi_out - psi_in);
                let duration = wait.max(turn.abs() / motion.turn_rad_per_s);
                let steps = (duration / dt_s).ceil().max(1.0) as usize;
                for k in 1..=steps {
                    let f = k as f64 / steps as f64;
                    states.push(State {
                        t_s: t + f * duration,
                        s_m: s,
                        psi_rad: psi_in + f * turn,
                    });
                }
                t += duration;
                v = 0.0;
                next_stop += 1;
                // Step past the stop so the heading looks along the next leg.
                continue;
            }
            break;
        }
        states.push(State {
            t_s: t,
            s_m: s,
            psi_rad: path.heading_at(s, reach),
        });
    }
    states
}

/// The state at time `t` by linear interpolation (headings along the
/// shorter arc); clamps outside the timeline.
pub(crate) fn state_at(states: &[State], t: f64) -> State {
    let k = states.partition_point(|st| st.t_s <= t);
    if k == 0 {
        return states[0];
    }
    if k >= states.len() {
        return states[states.len() - 1];
    }
    let (a, b) = (states[k - 1], states[k]);
    let f = if b.t_s > a.t_s {
        (t - a.t_s) / (b.t_s - a.t_s)
    } else {
        0.0
    };
    State {
        t_s: t,
        s_m: a.s_m + f * (b.s_m - a.s_m),
        psi_rad: a.psi_rad + f * dataset::wrap_angle(b.psi_rad - a.psi_rad),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn room_with_pillar() -> (Rect, Vec<Rect>) {
        let footprint = Rect::new(0.0, 0.0, 4.0, 3.0);
        let walls = vec![
            Rect::new(0.0, 0.0, 4.0, 0.05),
            Rect::new(0.0, 2.95, 4.0, 3.0),
            Rect::new(0.0, 0.0, 0.05, 3.0),
            Rect::new(3.95, 0.0, 4.0, 3.0),
            Rect::new(1.7, 0.8, 2.3, 2.2), // a pillar in the middle
        ];
        (footprint, walls)
    }

    #[test]
    fn astar_goes_around_the_pillar_with_clearance() {
        let (footprint, obstacles) = room_with_pillar();
        let grid = Grid::new(&footprint, &obstacles);
        assert!((grid.clearance_at(1.0, 1.5) - 0.7).abs() < 1e-6); // 0.7 m to the pillar
        let start = grid.cell(0.6, 1.5);
        let goal = grid.cell(3.4, 1.5);
        let mut points = grid.plan(start, goal, 0.3).expect("a way around exists");
        let mut pinned = vec![false; points.len()];
        pinned[0] = true;
        *pinned.last_mut().expect("non-empty") = true;
        smooth(&mut points, &pinned, &grid, 0.3, 50);
        for &(x, y) in &points {
            let exact = obstacles
                .iter()
                .fold(f64::INFINITY, |m, r| m.min(r.distance_m(x, y)));
            assert!(exact >= 0.29, "({x}, {y}) only {exact} m from an obstacle");
        }
        // Blocked when the gap is narrower than twice the clearance.
        assert!(grid.plan(start, goal, 0.75).is_none());
    }

    #[test]
    fn drive_stops_turns_and_keeps_speed() {
        let points: Vec<(f64, f64)> = (0..=20)
            .map(|i| (i as f64 * 0.1, 0.0))
            .chain((1..=20).map(|i| (2.0, i as f64 * 0.1)))
            .collect();
        let path = Path::new(points, &[20, 40]);
        assert!((path.length_m() - 4.0).abs() < 1e-9);
        let motion = Motion {
            speed_m_per_s: 0.3,
            accel_m_per_s2: 0.5,
            turn_rad_per_s: 0.5,
        };
        let states = drive(&path, &motion, |_| 1.0, &[(2.0, 1.0)], 0.0, 0.05);
        let last = states.last().expect("non-empty");
        assert!((last.s_m - 4.0).abs() < 1e-9);
        // 4 m at 0.3 m/s, plus the wait (the 90° turn takes π s > 1 s), plus braking.
        assert!(last.t_s > 4.0 / 0.3 + std::f64::consts::PI);
        assert!(last.t_s < 4.0 / 0.3 + std::f64::consts::PI + 3.0);
        let mid = state_at(&states, 3.0);
        assert!(mid.psi_rad.abs() < 1e-6, "heading along x at first");
        assert!((last.psi_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-6);
        for w in states.windows(2) {
            assert!(w[1].s_m >= w[0].s_m && w[1].t_s > w[0].t_s);
            assert!((w[1].s_m - w[0].s_m) <= 0.3 * (w[1].t_s - w[0].t_s) + 1e-9);
        }
    }
}
