//! Where things are: the arena's fixed boxes and a uniform grid of the robots' centres, and the
//! queries the sensors, the contact test and the grouping ask of them (rays, nearest points,
//! neighbours).
//!
//! Invariant: every answer is a minimum, a maximum or an "any" over the candidates, so it does
//! not depend on the order the grid hands them out in.

use super::geometry::{Block, ray_disc};
use rapier3d::math::Vec2;

/// Robots bucketed by the cell of their centre; rebuilt whenever the robots have moved.
#[derive(Debug, Clone)]
pub(crate) struct Grid {
    origin: Vec2,
    cell: f32,
    cols: usize,
    rows: usize,
    /// `start[c]..start[c + 1]` indexes `items` for cell `c`.
    start: Vec<u32>,
    items: Vec<u32>,
    cell_of: Vec<u32>,
    cursor: Vec<u32>,
}

impl Grid {
    /// A grid covering `[min, max]` with square cells of side `cell`; positions outside fall
    /// into the border cells.
    pub fn new(min: Vec2, max: Vec2, cell: f32) -> Grid {
        let size = (max - min).max(Vec2::splat(cell));
        let cols = ((size.x / cell).ceil() as usize).clamp(1, 4096);
        let rows = ((size.y / cell).ceil() as usize).clamp(1, 4096);
        Grid {
            origin: min,
            cell,
            cols,
            rows,
            start: vec![0; cols * rows + 1],
            items: Vec::new(),
            cell_of: Vec::new(),
            cursor: Vec::new(),
        }
    }

    fn col_row(&self, p: Vec2) -> (usize, usize) {
        let f = (p - self.origin) / self.cell;
        // `as` saturates (NaN → 0), so every position has a cell.
        let col = (f.x.floor().max(0.0) as usize).min(self.cols - 1);
        let row = (f.y.floor().max(0.0) as usize).min(self.rows - 1);
        (col, row)
    }

    /// Bucket `positions` (robot `i` at `positions[i]`): a counting sort, O(robots + cells).
    pub fn rebuild(&mut self, positions: &[Vec2]) {
        self.cell_of.clear();
        self.start.iter_mut().for_each(|s| *s = 0);
        for &p in positions {
            let (c, r) = self.col_row(p);
            let cell = r * self.cols + c;
            self.cell_of.push(cell as u32);
            self.start[cell + 1] += 1;
        }
        for c in 0..self.cols * self.rows {
            self.start[c + 1] += self.start[c];
        }
        self.items.clear();
        self.items.resize(positions.len(), 0);
        self.cursor.clone_from(&self.start);
        for (i, &cell) in self.cell_of.iter().enumerate() {
            let slot = &mut self.cursor[cell as usize];
            self.items[*slot as usize] = i as u32;
            *slot += 1;
        }
    }

    /// Every robot whose centre lies in a cell that overlaps the box `[lo, hi]` (a superset of
    /// the robots whose centre lies in the box).
    pub fn for_each_in(&self, lo: Vec2, hi: Vec2, mut f: impl FnMut(usize)) {
        let (c0, r0) = self.col_row(lo);
        let (c1, r1) = self.col_row(hi);
        for r in r0..=r1 {
            let row = r * self.cols;
            for c in c0..=c1 {
                let cell = row + c;
                for &i in &self.items[self.start[cell] as usize..self.start[cell + 1] as usize] {
                    f(i as usize);
                }
            }
        }
    }
}

/// The robots' discs and the fixed boxes, at one instant.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Scene<'a> {
    pub blocks: &'a [Block],
    pub grid: &'a Grid,
    pub centres: &'a [Vec2],
    pub radius: f32,
}

impl Scene<'_> {
    /// Robots other than `exclude` whose disc may meet the box `[lo, hi]`.
    pub fn robots_near(&self, lo: Vec2, hi: Vec2, exclude: usize, out: &mut Vec<usize>) {
        out.clear();
        let r = Vec2::splat(self.radius);
        self.grid.for_each_in(lo - r, hi + r, |j| {
            if j != exclude {
                out.push(j);
            }
        });
    }

    /// Distance along the ray to the first solid thing (box or a robot of `robots`), 0 if the
    /// origin is inside one, `None` if nothing lies within `max`.
    pub fn cast(&self, origin: Vec2, dir: Vec2, max: f32, robots: &[usize]) -> Option<f32> {
        let blocks = self.blocks.iter().filter_map(|b| b.ray(origin, dir, max));
        let discs = robots
            .iter()
            .filter_map(|&j| ray_disc(origin, dir, self.centres[j], self.radius))
            .filter(|&t| t <= max);
        blocks.chain(discs).reduce(f32::min)
    }

    /// Whether anything solid lies on the ray within `max`.
    pub fn blocked(&self, origin: Vec2, dir: Vec2, max: f32, robots: &[usize]) -> bool {
        self.blocks
            .iter()
            .any(|b| b.ray(origin, dir, max).is_some())
            || robots.iter().any(|&j| {
                ray_disc(origin, dir, self.centres[j], self.radius).is_some_and(|t| t <= max)
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_finds_every_robot_in_a_box() {
        let positions: Vec<Vec2> = (0..200)
            .map(|i| Vec2::new((i * 37 % 101) as f32 * 0.1, (i * 53 % 67) as f32 * 0.1))
            .chain([Vec2::new(-5.0, 50.0), Vec2::new(f32::NAN, 1.0)])
            .collect();
        let mut g = Grid::new(Vec2::ZERO, Vec2::new(10.0, 6.6), 0.7);
        g.rebuild(&positions);
        for (lo, hi) in [
            (Vec2::new(1.0, 1.0), Vec2::new(2.5, 1.5)),
            (Vec2::new(-1.0, -1.0), Vec2::new(20.0, 20.0)),
            (Vec2::new(9.5, 0.0), Vec2::new(9.6, 0.1)),
        ] {
            let mut found = Vec::new();
            g.for_each_in(lo, hi, |i| found.push(i));
            let mut unique = found.clone();
            unique.sort_unstable();
            unique.dedup();
            assert_eq!(unique.len(), found.len(), "no robot twice");
            for (i, p) in positions.iter().enumerate() {
                let inside = p.x >= lo.x && p.x <= hi.x && p.y >= lo.y && p.y <= hi.y;
                assert!(
                    !inside || found.contains(&i),
                    "{i} at {p:?} missed in {lo:?}..{hi:?}"
                );
            }
        }
        let mut all = Vec::new();
        g.for_each_in(Vec2::splat(-100.0), Vec2::splat(100.0), |i| all.push(i));
        assert_eq!(
            all.len(),
            positions.len(),
            "the border cells hold the strays"
        );
    }
}
