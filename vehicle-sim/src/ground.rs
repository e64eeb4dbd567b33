//! What the ground is made of at a point — verge, asphalt or lane paint —
//! rasterised once at 5 cm into tiles along the roads, so that a LiDAR frame
//! can look up thousands of ground returns in constant time each.

use nalgebra::Point2;

use road::markings;
use road::{Centerline, Road};

/// Cell size, m.
const CELL_M: f64 = 0.05;
/// Cells along a tile's side.
const TILE: usize = 128;
/// Step along a reference line between the quads that are filled, m.
const STEP_M: f64 = 0.5;

/// The material of the ground at a point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ground {
    /// Grass or gravel beside the road.
    Verge = 0,
    /// The carriageway's surface.
    Asphalt = 1,
    /// A painted line.
    Paint = 2,
}

/// The ground materials of a road network: a dense grid of tiles over the
/// network's bounding box, each tile allocated only where a road passes.
#[derive(Debug, Clone)]
pub struct GroundMap {
    /// Tile coordinates of the grid's first tile.
    origin: (i64, i64),
    /// Tiles along x and y.
    extent: (i64, i64),
    tiles: Vec<Option<Box<[u8]>>>,
}

impl GroundMap {
    /// Rasterises the carriageways and lane paint of `roads`.
    pub fn new(roads: &[Road], lines: &[Centerline]) -> Self {
        let (min, max) = road::bounds(lines);
        let margin = roads
            .iter()
            .map(|r| {
                r.cross_section
                    .left_edge()
                    .max(-r.cross_section.right_edge())
            })
            .fold(0.0, f64::max)
            + 1.0;
        let tile_m = CELL_M * TILE as f64;
        let origin = (
            ((min.x - margin) / tile_m).floor() as i64,
            ((min.y - margin) / tile_m).floor() as i64,
        );
        let end = (
            ((max.x + margin) / tile_m).floor() as i64,
            ((max.y + margin) / tile_m).floor() as i64,
        );
        let extent = (end.0 - origin.0 + 1, end.1 - origin.1 + 1);
        let mut map = Self {
            origin,
            extent,
            tiles: vec![None; (extent.0 * extent.1) as usize],
        };
        for (road, line) in roads.iter().zip(lines) {
            let cs = &road.cross_section;
            map.fill_band(
                line,
                0.0,
                line.length(),
                cs.right_edge(),
                cs.left_edge(),
                Ground::Asphalt,
            );
            for paint in markings::lines(cs) {
                let (lo, hi) = paint.band();
                for (s0, s1) in paint.spans(line.length()) {
                    map.fill_band(line, s0, s1, lo, hi, Ground::Paint);
                }
            }
        }
        map
    }

    /// The material at `p`.
    pub fn at(&self, p: &Point2<f64>) -> Ground {
        let (cx, cy) = ((p.x / CELL_M).floor() as i64, (p.y / CELL_M).floor() as i64);
        let Some(Some(tile)) = self.slot(cx, cy).map(|slot| &self.tiles[slot]) else {
            return Ground::Verge;
        };
        let index =
            cy.rem_euclid(TILE as i64) as usize * TILE + cx.rem_euclid(TILE as i64) as usize;
        match tile[index] {
            2 => Ground::Paint,
            1 => Ground::Asphalt,
            _ => Ground::Verge,
        }
    }

    /// The index of the tile that holds cell (`cx`, `cy`), if inside the grid.
    fn slot(&self, cx: i64, cy: i64) -> Option<usize> {
        let tx = cx.div_euclid(TILE as i64) - self.origin.0;
        let ty = cy.div_euclid(TILE as i64) - self.origin.1;
        ((0..self.extent.0).contains(&tx) && (0..self.extent.1).contains(&ty))
            .then(|| (ty * self.extent.0 + tx) as usize)
    }

    /// Marks the band between offsets `lo` and `hi` from `s0` to `s1` (a
    /// higher material overwrites a lower one).
    fn fill_band(&mut self, line: &Centerline, s0: f64, s1: f64, lo: f64, hi: f64, ground: Ground) {
        let n = ((s1 - s0) / STEP_M).ceil().max(1.0) as usize;
        let at =
            |i: usize, offset: f64| line.point_at(s0 + (s1 - s0) * i as f64 / n as f64, offset);
        for i in 0..n {
            let quad = [at(i, lo), at(i + 1, lo), at(i + 1, hi), at(i, hi)];
            self.fill_quad(&quad, ground as u8);
        }
    }

    /// Fills the cells whose centres lie in a convex quadrilateral.
    fn fill_quad(&mut self, quad: &[Point2<f64>; 4], value: u8) {
        let min = quad
            .iter()
            .fold(Point2::new(f64::INFINITY, f64::INFINITY), |m, p| m.inf(p));
        let max = quad
            .iter()
            .fold(Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY), |m, p| {
                m.sup(p)
            });
        let orientation = (quad[1] - quad[0]).perp(&(quad[2] - quad[0])).signum();
        let inside = |p: &Point2<f64>| {
            (0..4).all(|k| {
                let (a, b) = (quad[k], quad[(k + 1) % 4]);
                (b - a).perp(&(p - a)) * orientation >= 0.0
            })
        };
        let (x0, x1) = (
            (min.x / CELL_M).floor() as i64,
            (max.x / CELL_M).ceil() as i64,
        );
        let (y0, y1) = (
            (min.y / CELL_M).floor() as i64,
            (max.y / CELL_M).ceil() as i64,
        );
        for cy in y0..=y1 {
            for cx in x0..=x1 {
                let center = Point2::new((cx as f64 + 0.5) * CELL_M, (cy as f64 + 0.5) * CELL_M);
                if !inside(&center) {
                    continue;
                }
                let Some(slot) = self.slot(cx, cy) else {
                    continue;
                };
                let tile =
                    self.tiles[slot].get_or_insert_with(|| vec![0; TILE * TILE].into_boxed_slice());
                let index = cy.rem_euclid(TILE as i64) as usize * TILE
                    + cx.rem_euclid(TILE as i64) as usize;
                tile[index] = tile[index].max(value);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use road::RoadNetwork;
    use road::markings::{DASH_M, DASH_PERIOD_M, LINE_WIDTH_M};

    #[test]
    fn agrees_with_the_road_geometry() {
        let network = RoadNetwork::paper_test_road();
        let lines: Vec<_> = network.roads.iter().map(Centerline::new).collect();
        let map = GroundMap::new(&network.roads, &lines);
        let paint = markings::lines(&network.roads[0].cross_section);
        let line = &lines[0];
        let mut checked = 0;
        for i in 0..2000 {
            let s = f64::from(i) * 0.311;
            let offset = -9.0 + f64::from(i % 180) * 0.1;
            let p = line.point_at(s, offset);
            // Stay clear of the edges of lines and bands, where cells straddle.
            let near_edge = paint
                .iter()
                .any(|l| ((offset - l.offset).abs() - LINE_WIDTH_M / 2.0).abs() < 0.06)
                || (offset.abs() - 7.0).abs() < 0.06
                || (s.rem_euclid(DASH_PERIOD_M) - DASH_M).abs() < 0.06
                || s.rem_euclid(DASH_PERIOD_M) < 0.06;
            if near_edge {
                continue;
            }
            let expected = if offset.abs() > 7.0 {
                Ground::Verge
            } else if markings::is_painted(&paint, s, offset) {
                Ground::Paint
            } else {
                Ground::Asphalt
            };
            assert_eq!(map.at(&p), expected, "s {s}, offset {offset}");
            checked += 1;
        }
        assert!(checked > 1500);
    }
}
