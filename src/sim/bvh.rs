//! A bounding volume hierarchy over a triangle mesh: binned-SAH build, closest-hit traversal,
//! and refit. People are skinned anew every frame but keep their triangle topology, so their
//! tree is built once (from a posed frame) and refit per frame in O(triangles), which is what
//! lets a frame with many people stay fast.

use super::geom::{Aabb, V3, ray_triangle};

/// Triangles per leaf at most; a handful keeps leaves cache friendly without deep trees.
const LEAF_MAX: usize = 4;
/// Split candidates per axis in the binned SAH build.
const BINS: usize = 12;

#[derive(Debug, Clone, Copy)]
struct Node {
    bb: Aabb,
    /// Leaf: first triangle slot; inner: index of the left child (the right one follows).
    first: u32,
    /// Triangles in a leaf; 0 for an inner node.
    count: u32,
}

/// A hit: distance along the ray and the triangle's index in the mesh's face list.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    pub t: f32,
    pub tri: u32,
}

#[derive(Debug, Clone)]
pub struct Bvh {
    nodes: Vec<Node>,
    /// Faces in leaf order (copied so traversal reads them sequentially) and, per slot, the
    /// face's index in the original list.
    faces: Vec<[u32; 3]>,
    tri_id: Vec<u32>,
}

fn tri_bounds(v: &[V3], f: [u32; 3]) -> Aabb {
    let mut b = Aabb::EMPTY;
    for &i in &f {
        b.grow(v[i as usize]);
    }
    b
}

impl Bvh {
    /// Builds over `faces` (vertex indices into `vertices`). Faces whose indices are out of
    /// range are the caller's bug; the body model loader validates them.
    pub fn build(vertices: &[V3], faces: &[[u32; 3]]) -> Bvh {
        let n = faces.len();
        let boxes: Vec<Aabb> = faces.iter().map(|&f| tri_bounds(vertices, f)).collect();
        let cent: Vec<V3> = boxes.iter().map(|b| b.center()).collect();
        let mut idx: Vec<u32> = (0..n as u32).collect();
        let mut nodes = Vec::with_capacity(2 * n.max(1));
        nodes.push(Node {
            bb: Aabb::EMPTY,
            first: 0,
            count: n as u32,
        });
        // Work list of nodes to split (depth-first order keeps children after parents).
        let mut stack = vec![0usize];
        while let Some(ni) = stack.pop() {
            let (first, count) = (nodes[ni].first as usize, nodes[ni].count as usize);
            let mut bb = Aabb::EMPTY;
            let mut cb = Aabb::EMPTY;
            for &t in &idx[first..first + count] {
                bb.merge(&boxes[t as usize]);
                cb.grow(cent[t as usize]);
            }
            nodes[ni].bb = bb;
            if count <= LEAF_MAX {
                continue;
            }
            let Some(mid) = sah_split(&mut idx[first..first + count], &boxes, &cent, &cb, &bb)
            else {
                continue;
            };
            let left = nodes.len() as u32;
            nodes.push(Node {
                bb: Aabb::EMPTY,
                first: first as u32,
                count: mid as u32,
            });
            nodes.push(Node {
                bb: Aabb::EMPTY,
                first: (first + mid) as u32,
                count: (count - mid) as u32,
            });
            nodes[ni].first = left;
            nodes[ni].count = 0;
            stack.push(left as usize + 1);
            stack.push(left as usize);
        }
        let faces_sorted = idx.iter().map(|&t| faces[t as usize]).collect();
        Bvh {
            nodes,
            faces: faces_sorted,
            tri_id: idx,
        }
    }

    pub fn bounds(&self) -> Aabb {
        self.nodes.first().map(|n| n.bb).unwrap_or(Aabb::EMPTY)
    }

    pub fn num_nodes(&self) -> usize {
        self.nodes.len()
    }

    /// Recomputes every box for moved vertices (same topology). Children always follow their
    /// parent in `nodes`, so one reverse pass is bottom-up.
    pub fn refit(&mut self, vertices: &[V3]) {
        for i in (0..self.nodes.len()).rev() {
            let n = self.nodes[i];
            let bb = if n.count > 0 {
                let mut b = Aabb::EMPTY;
                for f in &self.faces[n.first as usize..(n.first + n.count) as usize] {
                    for &v in f {
                        b.grow(vertices[v as usize]);
                    }
                }
                b
            } else {
                let mut b = self.nodes[n.first as usize].bb;
                b.merge(&self.nodes[n.first as usize + 1].bb);
                b
            };
            self.nodes[i].bb = bb;
        }
    }

    /// The closest hit of the ray `o + t d` with `t < tmax`.
    #[inline]
    pub fn intersect(&self, vertices: &[V3], o: V3, d: V3, tmax: f32) -> Option<Hit> {
        if self.nodes.is_empty() {
            return None;
        }
        let inv = d.map(|x| 1.0 / x);
        let mut best = tmax;
        let mut hit = None;
        let mut stack = [0u32; 64];
        let mut sp = 0usize;
        if self.nodes[0].bb.ray_entry(o, inv, best).is_infinite() {
            return None;
        }
        let mut cur = 0u32;
        loop {
            let n = &self.nodes[cur as usize];
            if n.count > 0 {
                let s = n.first as usize;
                for k in s..s + n.count as usize {
                    let f = self.faces[k];
                    let (a, b, c) = (
                        vertices[f[0] as usize],
                        vertices[f[1] as usize],
                        vertices[f[2] as usize],
                    );
                    if let Some(t) = ray_triangle(o, d, a, b, c, best) {
                        best = t;
                        hit = Some(Hit {
                            t,
                            tri: self.tri_id[k],
                        });
                    }
                }
            } else {
                let (l, r) = (n.first, n.first + 1);
                let tl = self.nodes[l as usize].bb.ray_entry(o, inv, best);
                let tr = self.nodes[r as usize].bb.ray_entry(o, inv, best);
                // Visit the nearer child first; push the farther one if it is hit at all.
                let (near, tn, far, tf) = if tl <= tr {
                    (l, tl, r, tr)
                } else {
                    (r, tr, l, tl)
                };
                if tn.is_finite() {
                    if tf.is_finite() && sp < stack.len() {
                        stack[sp] = far;
                        sp += 1;
                    }
                    cur = near;
                    continue;
                }
            }
            // Pop, skipping nodes already farther than the best hit.
            loop {
                if sp == 0 {
                    return hit;
                }
                sp -= 1;
                let c = stack[sp];
                if self.nodes[c as usize]
                    .bb
                    .ray_entry(o, inv, best)
                    .is_finite()
                {
                    cur = c;
                    break;
                }
            }
        }
    }
}

/// Partitions `idx` by the cheapest binned SAH plane; returns the left count, or `None` when
/// no split beats a leaf of this size (then the node stays a larger leaf).
fn sah_split(idx: &mut [u32], boxes: &[Aabb], cent: &[V3], cb: &Aabb, bb: &Aabb) -> Option<usize> {
    let n = idx.len();
    let mut best = (f32::INFINITY, 0usize, 0usize);
    for axis in 0..3 {
        let (lo, hi) = (cb.min[axis], cb.max[axis]);
        if hi - lo <= 1e-9 {
            continue;
        }
        let k = BINS as f32 / (hi - lo);
        let bin_of = |t: u32| (((cent[t as usize][axis] - lo) * k) as usize).min(BINS - 1);
        let mut bins = [(Aabb::EMPTY, 0usize); BINS];
        for &t in idx.iter() {
            let b = &mut bins[bin_of(t)];
            b.0.merge(&boxes[t as usize]);
            b.1 += 1;
        }
        // Sweep from the right to get the right side's area and count for each plane.
        let mut right = [(0.0f32, 0usize); BINS];
        let (mut rb, mut rc) = (Aabb::EMPTY, 0);
        for i in (1..BINS).rev() {
            rb.merge(&bins[i].0);
            rc += bins[i].1;
            right[i] = (rb.half_area(), rc);
        }
        let (mut lb, mut lc) = (Aabb::EMPTY, 0);
        for i in 0..BINS - 1 {
            lb.merge(&bins[i].0);
            lc += bins[i].1;
            let (ra, rc) = right[i + 1];
            if lc == 0 || rc == 0 {
                continue;
            }
            let cost = lb.half_area() * lc as f32 + ra * rc as f32;
            if cost < best.0 {
                best = (cost, axis, i);
            }
        }
    }
    if !best.0.is_finite() {
        // All centroids coincide: split in the middle so that the tree still terminates.
        return (n > LEAF_MAX * 4).then_some(n / 2);
    }
    if best.0 >= bb.half_area() * n as f32 && n <= 16 {
        return None;
    }
    let (axis, plane) = (best.1, best.2);
    let (lo, hi) = (cb.min[axis], cb.max[axis]);
    let k = BINS as f32 / (hi - lo);
    let mut i = 0;
    for j in 0..n {
        let b = (((cent[idx[j] as usize][axis] - lo) * k) as usize).min(BINS - 1);
        if b <= plane {
            idx.swap(i, j);
            i += 1;
        }
    }
    Some(i)
}

#[cfg(test)]
mod tests {
    use super::super::rng::Rng;
    use super::*;

    /// Random triangles: the tree's closest hit must equal brute force, before and after a
    /// refit to moved vertices.
    #[test]
    fn closest_hit_matches_brute_force_and_survives_refit() {
        let mut rng = Rng::new(3);
        let mut v: Vec<V3> = Vec::new();
        let mut f = Vec::new();
        for i in 0..600u32 {
            let c = [
                rng.range(-5.0, 5.0),
                rng.range(-5.0, 5.0),
                rng.range(-5.0, 5.0),
            ];
            for _ in 0..3 {
                v.push([
                    c[0] + rng.range(-0.4, 0.4),
                    c[1] + rng.range(-0.4, 0.4),
                    c[2] + rng.range(-0.4, 0.4),
                ]);
            }
            f.push([3 * i, 3 * i + 1, 3 * i + 2]);
        }
        let mut bvh = Bvh::build(&v, &f);
        for round in 0..2 {
            let mut hits = 0;
            for _ in 0..2000 {
                let o = [rng.range(-8.0, 8.0), rng.range(-8.0, 8.0), 9.0];
                let d = super::super::geom::normalize([
                    rng.range(-0.5, 0.5),
                    rng.range(-0.5, 0.5),
                    -1.0,
                ]);
                let brute = f
                    .iter()
                    .enumerate()
                    .fold(None, |best: Option<Hit>, (i, t)| {
                        let tm = best.map_or(100.0, |h| h.t);
                        match ray_triangle(
                            o,
                            d,
                            v[t[0] as usize],
                            v[t[1] as usize],
                            v[t[2] as usize],
                            tm,
                        ) {
                            Some(t) => Some(Hit { t, tri: i as u32 }),
                            None => best,
                        }
                    });
                let got = bvh.intersect(&v, o, d, 100.0);
                assert_eq!(got.map(|h| h.tri), brute.map(|h| h.tri), "round {round}");
                hits += got.is_some() as usize;
            }
            assert!(hits > 200, "the test must exercise hits ({hits})");
            for p in v.iter_mut() {
                p[0] += 0.3 * p[2].sin();
            }
            bvh.refit(&v);
        }
    }
}
