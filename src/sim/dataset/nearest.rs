//! Exact nearest-vertex queries on a posed body mesh through a uniform grid, rebuilt per
//! frame (counting sort, O(V)), so that each point's true nearest vertex (what vertex-guided
//! distillation trains against) costs a few cells instead of a scan of every vertex.

use crate::sim::geom::{Aabb, V3, dist2};

pub struct VertexGrid {
    cell: f32,
    origin: V3,
    dims: [usize; 3],
    start: Vec<u32>,
    items: Vec<u32>,
}

impl Default for VertexGrid {
    fn default() -> Self {
        VertexGrid::new()
    }
}

impl VertexGrid {
    pub fn new() -> VertexGrid {
        VertexGrid {
            cell: 0.05,
            origin: [0.0; 3],
            dims: [1; 3],
            start: Vec::new(),
            items: Vec::new(),
        }
    }

    fn cell_of(&self, p: V3) -> [usize; 3] {
        std::array::from_fn(|k| {
            (((p[k] - self.origin[k]) / self.cell).max(0.0) as usize).min(self.dims[k] - 1)
        })
    }

    fn index(&self, c: [usize; 3]) -> usize {
        (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]
    }

    /// Rebuilds over `verts` with cells of `cell` metres.
    pub fn build(&mut self, verts: &[V3], cell: f32) {
        let mut bb = Aabb::EMPTY;
        verts.iter().for_each(|v| bb.grow(*v));
        self.cell = cell;
        self.origin = bb.min;
        self.dims =
            std::array::from_fn(|k| (((bb.max[k] - bb.min[k]) / cell) as usize + 1).clamp(1, 512));
        let n = self.dims.iter().product::<usize>();
        self.start.clear();
        self.start.resize(n + 1, 0);
        for v in verts {
            let i = self.index(self.cell_of(*v));
            self.start[i + 1] += 1;
        }
        for i in 0..n {
            self.start[i + 1] += self.start[i];
        }
        self.items.clear();
        self.items.resize(verts.len(), 0);
        let mut fill = self.start.clone();
        for (vi, v) in verts.iter().enumerate() {
            let i = self.index(self.cell_of(*v));
            self.items[fill[i] as usize] = vi as u32;
            fill[i] += 1;
        }
    }

    /// The index of the vertex nearest `p` (exact): rings of cells around `p`'s cell, until
    /// the best distance found is inside what the searched rings cover.
    pub fn nearest(&self, verts: &[V3], p: V3) -> u32 {
        let c = self.cell_of(p);
        // Distance from p to the grid's box: cells beyond it are no closer than that.
        let mut best = (f32::INFINITY, 0u32);
        let max_r = *self.dims.iter().max().unwrap_or(&1);
        for r in 0..=max_r {
            let lo: [usize; 3] = std::array::from_fn(|k| c[k].saturating_sub(r));
            let hi: [usize; 3] = std::array::from_fn(|k| (c[k] + r).min(self.dims[k] - 1));
            for z in lo[2]..=hi[2] {
                for y in lo[1]..=hi[1] {
                    for x in lo[0]..=hi[0] {
                        // Only the shell of this ring; inner cells were searched already.
                        let shell = x == lo[0]
                            || x == hi[0]
                            || y == lo[1]
                            || y == hi[1]
                            || z == lo[2]
                            || z == hi[2];
                        if r > 0 && !shell {
                            continue;
                        }
                        let i = self.index([x, y, z]);
                        for &vi in &self.items[self.start[i] as usize..self.start[i + 1] as usize] {
                            let d = dist2(verts[vi as usize], p);
                            if d < best.0 {
                                best = (d, vi);
                            }
                        }
                    }
                }
            }
            // Every vertex not yet seen is at least r cells (minus p's offset in its cell)
            // away; p may lie outside the grid, which only makes that bound safer.
            let covered = r as f32 * self.cell;
            if best.0.is_finite() && best.0.sqrt() <= covered {
                break;
            }
        }
        best.1
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::rng::Rng;

    #[test]
    fn nearest_matches_brute_force() {
        let mut rng = Rng::new(9);
        let verts: Vec<V3> = (0..3000)
            .map(|_| {
                [
                    rng.range(-0.3, 0.3),
                    rng.range(-0.2, 0.2),
                    rng.range(0.0, 1.8),
                ]
            })
            .collect();
        let mut g = VertexGrid::new();
        g.build(&verts, 0.05);
        for _ in 0..500 {
            let p = [
                rng.range(-0.6, 0.6),
                rng.range(-0.5, 0.5),
                rng.range(-0.3, 2.1),
            ];
            let brute = (0..verts.len())
                .min_by(|&a, &b| dist2(verts[a], p).total_cmp(&dist2(verts[b], p)))
                .unwrap();
            let got = g.nearest(&verts, p) as usize;
            assert_eq!(dist2(verts[got], p), dist2(verts[brute], p));
        }
    }
}
