//! Minimum-cost assignment (Kuhn-Munkres, the O(n^3) potentials form) with preallocated
//! buffers, so the tracker assigns without allocating. Rectangular problems are solved by
//! padding to a square with a cost no real pair reaches.

/// Cost of a padded (dummy) pair; also what callers put for pairs outside the gate.
pub const FORBIDDEN: f32 = 1e6;

pub struct Hungarian {
    cap: usize,
    cost: Vec<f32>,
    u: Vec<f64>,
    v: Vec<f64>,
    p: Vec<usize>,
    way: Vec<usize>,
    minv: Vec<f64>,
    used: Vec<bool>,
    /// Per row: the column assigned (or `usize::MAX`).
    pub row_to_col: Vec<usize>,
}

impl Hungarian {
    /// Buffers for up to `cap` rows and columns.
    pub fn new(cap: usize) -> Hungarian {
        Hungarian {
            cap,
            cost: vec![FORBIDDEN; cap * cap],
            u: vec![0.0; cap + 1],
            v: vec![0.0; cap + 1],
            p: vec![0; cap + 1],
            way: vec![0; cap + 1],
            minv: vec![0.0; cap + 1],
            used: vec![false; cap + 1],
            row_to_col: vec![usize::MAX; cap],
        }
    }

    pub fn capacity(&self) -> usize {
        self.cap
    }

    /// Solves for `rows` x `cols` costs given by `cost(r, c)` (both at most the capacity;
    /// larger inputs are truncated). Pairs whose cost is `FORBIDDEN` or more are left
    /// unassigned in `row_to_col`.
    pub fn solve(
        &mut self,
        rows: usize,
        cols: usize,
        cost: impl Fn(usize, usize) -> f32,
    ) -> &[usize] {
        let (rows, cols) = (rows.min(self.cap), cols.min(self.cap));
        let n = rows.max(cols);
        for r in 0..n {
            for c in 0..n {
                self.cost[r * n + c] = if r < rows && c < cols {
                    cost(r, c).min(FORBIDDEN)
                } else {
                    FORBIDDEN
                };
            }
        }
        let (u, v, p, way, minv, used) = (
            &mut self.u,
            &mut self.v,
            &mut self.p,
            &mut self.way,
            &mut self.minv,
            &mut self.used,
        );
        u[..=n].fill(0.0);
        v[..=n].fill(0.0);
        p[..=n].fill(0);
        way[..=n].fill(0);
        // 1-based rows/columns, column 0 a virtual start (e-maxx formulation).
        for i in 1..=n {
            p[0] = i;
            let mut j0 = 0usize;
            minv[..=n].fill(f64::INFINITY);
            used[..=n].fill(false);
            loop {
                used[j0] = true;
                let i0 = p[j0];
                let mut delta = f64::INFINITY;
                let mut j1 = 0usize;
                for j in 1..=n {
                    if !used[j] {
                        let cur = self.cost[(i0 - 1) * n + (j - 1)] as f64 - u[i0] - v[j];
                        if cur < minv[j] {
                            minv[j] = cur;
                            way[j] = j0;
                        }
                        if minv[j] < delta {
                            delta = minv[j];
                            j1 = j;
                        }
                    }
                }
                for j in 0..=n {
                    if used[j] {
                        u[p[j]] += delta;
                        v[j] -= delta;
                    } else {
                        minv[j] -= delta;
                    }
                }
                j0 = j1;
                if p[j0] == 0 {
                    break;
                }
            }
            loop {
                let j1 = way[j0];
                p[j0] = p[j1];
                j0 = j1;
                if j0 == 0 {
                    break;
                }
            }
        }
        self.row_to_col[..rows].fill(usize::MAX);
        for j in 1..=n {
            let (r, c) = (p[j].wrapping_sub(1), j - 1);
            if r < rows && c < cols && self.cost[r * n + c] < FORBIDDEN {
                self.row_to_col[r] = c;
            }
        }
        &self.row_to_col[..rows]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(costs: &[Vec<f32>]) -> f32 {
        // All permutations of columns for a 3 x 3 or smaller problem.
        let n = costs.len();
        let mut best = f32::INFINITY;
        let mut perm: Vec<usize> = (0..n).collect();
        fn rec(k: usize, perm: &mut Vec<usize>, costs: &[Vec<f32>], best: &mut f32) {
            if k == perm.len() {
                *best = best.min((0..perm.len()).map(|r| costs[r][perm[r]]).sum());
                return;
            }
            for i in k..perm.len() {
                perm.swap(k, i);
                rec(k + 1, perm, costs, best);
                perm.swap(k, i);
            }
        }
        rec(0, &mut perm, costs, &mut best);
        best
    }

    #[test]
    fn matches_brute_force_on_small_problems() {
        let mut h = Hungarian::new(8);
        let mut seed = 7u32;
        for _ in 0..200 {
            let n = 1 + (seed as usize % 5);
            let costs: Vec<Vec<f32>> = (0..n)
                .map(|_| {
                    (0..n)
                        .map(|_| {
                            seed = seed.wrapping_mul(1_103_515_245).wrapping_add(12345);
                            (seed >> 8) as f32 / (1 << 24) as f32
                        })
                        .collect()
                })
                .collect();
            let a = h.solve(n, n, |r, c| costs[r][c]).to_vec();
            let got: f32 = a.iter().enumerate().map(|(r, &c)| costs[r][c]).sum();
            assert!((got - brute(&costs)).abs() < 1e-5);
        }
    }

    #[test]
    fn rectangular_and_forbidden_pairs_stay_unassigned() {
        let mut h = Hungarian::new(4);
        // Two tracks, three detections; track 1 can only take detection 2.
        let c = [[0.5, 0.1, FORBIDDEN], [FORBIDDEN, FORBIDDEN, 0.3]];
        assert_eq!(h.solve(2, 3, |r, k| c[r][k]), &[1, 2]);
        // Three tracks, one detection everyone wants: the cheapest gets it.
        let c = [[0.9], [0.2], [0.5]];
        assert_eq!(h.solve(3, 1, |r, k| c[r][k]), &[usize::MAX, 0, usize::MAX]);
        // Nothing allowed.
        assert_eq!(h.solve(1, 1, |_, _| FORBIDDEN), &[usize::MAX]);
    }
}
