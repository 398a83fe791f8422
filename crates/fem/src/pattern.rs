//! Sparsity pattern of a P1 operator (full, both triangles, sorted rows in each column) with
//! `block` dofs per node (1: scalar field, 3: displacement), and the element-to-slot map: for tet e,
//! local row r = a * block + c (vertex a, component c) and local column s, `slots(e)[r * n + s]` is the
//! position of that entry in the CSC value array. Built once per mesh; every later assembly writes
//! straight into the value array (no triplets, no sorting), see docs/style.md "Facts worth knowing".

use faer::sparse::{SparseColMat, SymbolicSparseColMat};
use rayon::prelude::*;

/// CSC pattern plus element-to-slot map.
#[derive(Debug, Clone)]
pub struct Pattern {
    pub n_dofs: usize,
    pub block: usize,
    pub symbolic: SymbolicSparseColMat<usize>,
    slots: Vec<u32>,
    n_local: usize,
    /// node adjacency (sorted) and the position of each node's first column entry
    adj: Vec<Vec<u32>>,
    node_col_start: Vec<usize>,
}

impl Pattern {
    /// Pattern of the operator coupling all dofs of the nodes of each tet.
    pub fn new(n_nodes: usize, tets: &[[u32; 4]], block: usize) -> Self {
        Self::with_groups(n_nodes, tets, block, &[])
    }

    /// Pattern of the tets plus full coupling among the nodes of each extra `group` (e.g. the node
    /// patches of an averaged-nodal-pressure formulation). Slots are built for the tets only; use
    /// [`Pattern::node_block`] for the groups.
    pub fn with_groups(
        n_nodes: usize,
        tets: &[[u32; 4]],
        block: usize,
        groups: &[Vec<u32>],
    ) -> Self {
        Self::with_elements(n_nodes, tets, block, groups)
    }

    /// Pattern of elements with N nodes each (4: P1 tets, 10: P2 tets, see [`crate::p2`]) plus
    /// the extra `groups`; slots are built for the elements (local size N * block).
    pub fn with_elements<const N: usize>(
        n_nodes: usize,
        tets: &[[u32; N]],
        block: usize,
        groups: &[Vec<u32>],
    ) -> Self {
        assert!(block >= 1);
        // node adjacency (sorted, deduplicated), including the node itself
        let mut adj: Vec<Vec<u32>> = vec![Vec::new(); n_nodes];
        for t in tets {
            for &a in t {
                for &b in t {
                    adj[a as usize].push(b);
                }
            }
        }
        for g in groups {
            for &a in g {
                adj[a as usize].extend_from_slice(g);
            }
        }
        adj.par_iter_mut().for_each(|v| {
            v.sort_unstable();
            v.dedup();
        });
        let n_dofs = n_nodes * block;
        let mut col_ptr = Vec::with_capacity(n_dofs + 1);
        let nnz: usize = adj.iter().map(|v| v.len()).sum::<usize>() * block * block;
        assert!(nnz < u32::MAX as usize, "pattern too large for u32 slots");
        let mut row_idx = Vec::with_capacity(nnz);
        // node_col_start[n]: position of the first entry of column (n*block) ; every column of node n
        // has the same length adj[n].len()*block.
        let mut node_col_start = vec![0usize; n_nodes];
        col_ptr.push(0);
        for (n, nb) in adj.iter().enumerate() {
            node_col_start[n] = row_idx.len();
            for _c in 0..block {
                for &m in nb {
                    for r in 0..block {
                        row_idx.push(m as usize * block + r);
                    }
                }
                col_ptr.push(row_idx.len());
            }
        }
        let symbolic = SymbolicSparseColMat::new_checked(n_dofs, n_dofs, col_ptr, None, row_idx);
        let n_local = N * block;
        let mut slots = vec![0u32; tets.len() * n_local * n_local];
        slots
            .par_chunks_mut(n_local * n_local)
            .zip(tets.par_iter())
            .for_each(|(s, t)| {
                for (b, &nb) in t.iter().enumerate() {
                    let col_len = adj[nb as usize].len() * block;
                    for (a, &na) in t.iter().enumerate() {
                        // position of node na in column-node nb's adjacency
                        let k = adj[nb as usize]
                            .binary_search(&na)
                            .expect("node in its own adjacency");
                        for c in 0..block {
                            for r in 0..block {
                                let pos = node_col_start[nb as usize] + c * col_len + k * block + r;
                                s[(a * block + r) * n_local + b * block + c] = pos as u32;
                            }
                        }
                    }
                }
            });
        Self {
            n_dofs,
            block,
            symbolic,
            slots,
            n_local,
            adj,
            node_col_start,
        }
    }

    /// For row node `row` and column node `col`: (base, stride) such that entry (row*block + r,
    /// col*block + c) sits at `base + c * stride + r`; `None` if the nodes are not coupled.
    pub fn node_block(&self, row: u32, col: u32) -> Option<(usize, usize)> {
        let nb = &self.adj[col as usize];
        let k = nb.binary_search(&row).ok()?;
        let stride = nb.len() * self.block;
        Some((self.node_col_start[col as usize] + k * self.block, stride))
    }

    /// Position in the value array of the first entry of node `n`'s columns (`nnz()` for
    /// `n == n_nodes`): the columns of nodes n0..n1 own the value range
    /// `node_slot(n0)..node_slot(n1)`.
    pub fn node_slot(&self, n: usize) -> usize {
        self.node_col_start.get(n).copied().unwrap_or(self.nnz())
    }

    /// Node boundaries 0 = n_0 <= n_1 <= ... <= n_parts = n_nodes that split the value array into
    /// `parts` column ranges of about equal length (for a parallel scatter that gives each thread
    /// its own range).
    pub fn node_split(&self, parts: usize) -> Vec<usize> {
        let nn = self.adj.len();
        let parts = parts.max(1);
        let nnz = self.nnz();
        let mut out = vec![0usize];
        for p in 1..parts {
            let target = nnz * p / parts;
            let n = self.node_col_start.partition_point(|&s| s < target);
            out.push(n.max(*out.last().unwrap()));
        }
        out.push(nn);
        out
    }

    /// Number of stored entries.
    pub fn nnz(&self) -> usize {
        self.symbolic.row_idx().len()
    }

    /// Local matrix size (nodes per element * block).
    pub fn n_local(&self) -> usize {
        self.n_local
    }

    /// Slots of tet `e`, row-major local ordering.
    pub fn slots(&self, e: usize) -> &[u32] {
        let m = self.n_local * self.n_local;
        &self.slots[e * m..(e + 1) * m]
    }

    /// A zero value array for this pattern.
    pub fn zeros(&self) -> Vec<f64> {
        vec![0.0; self.nnz()]
    }

    /// Position of entry (row, col) in the value array, if stored.
    pub fn find(&self, row: usize, col: usize) -> Option<usize> {
        let cp = self.symbolic.col_ptr();
        let ri = &self.symbolic.row_idx()[cp[col]..cp[col + 1]];
        ri.binary_search(&row).ok().map(|k| cp[col] + k)
    }

    /// For each stored entry (row, col), the position of (col, row): the map that transposes a
    /// value array in place of this (structurally symmetric) pattern.
    pub fn transpose_slots(&self) -> Vec<usize> {
        let cp = self.symbolic.col_ptr();
        let ri = self.symbolic.row_idx();
        let mut slots = vec![0usize; ri.len()];
        for j in 0..self.n_dofs {
            for k in cp[j]..cp[j + 1] {
                slots[k] = self.find(j, ri[k]).expect("symmetric pattern");
            }
        }
        slots
    }

    /// A faer matrix with this pattern and the given values.
    pub fn to_matrix(&self, vals: &[f64]) -> SparseColMat<usize, f64> {
        assert_eq!(vals.len(), self.nnz());
        SparseColMat::new(self.symbolic.clone(), vals.to_vec())
    }

    /// y = A x for the values `vals` on this pattern.
    pub fn mul_vec(&self, vals: &[f64], x: &[f64], y: &mut [f64]) {
        let cp = self.symbolic.col_ptr();
        let ri = self.symbolic.row_idx();
        y.iter_mut().for_each(|v| *v = 0.0);
        for j in 0..self.n_dofs {
            let xj = x[j];
            for k in cp[j]..cp[j + 1] {
                y[ri[k]] += vals[k] * xj;
            }
        }
    }

    /// y = A x from the values of A^T (`vals_t[k] = vals[transpose_slots()[k]]`), row by row
    /// (column i of the pattern lists the entries of row i of A), the rows in parallel: each y_i
    /// sums A_ij x_j over increasing j as [`Pattern::mul_vec`] does, so the result is bitwise
    /// that of `mul_vec(vals, x, y)` whatever the thread count.
    pub fn mul_vec_rows(&self, vals_t: &[f64], x: &[f64], y: &mut [f64]) {
        let cp = self.symbolic.col_ptr();
        let ri = self.symbolic.row_idx();
        y.par_chunks_mut(256).enumerate().for_each(|(c, yc)| {
            for (q, yi) in yc.iter_mut().enumerate() {
                let i = c * 256 + q;
                let mut s = 0.0;
                for k in cp[i]..cp[i + 1] {
                    s += vals_t[k] * x[ri[k]];
                }
                *yi = s;
            }
        });
    }

    /// The values of A^T on this pattern from those of A (`transpose_slots`), in parallel.
    pub fn transpose_values(&self, vals: &[f64], slots: &[usize]) -> Vec<f64> {
        slots.par_iter().map(|&t| vals[t]).collect()
    }

    /// Y = A X for k columns stored one after the other (column-major n x k): the values are read
    /// once for all columns; each column gets the arithmetic of [`Pattern::mul_vec`].
    pub fn mul_block(&self, vals: &[f64], x: &[f64], y: &mut [f64], k: usize) {
        if k == 1 {
            return self.mul_vec(vals, x, y);
        }
        let n = self.n_dofs;
        assert!(x.len() == n * k && y.len() == n * k);
        let cp = self.symbolic.col_ptr();
        let ri = self.symbolic.row_idx();
        y.iter_mut().for_each(|v| *v = 0.0);
        for j in 0..n {
            for kk in cp[j]..cp[j + 1] {
                let (a, i) = (vals[kk], ri[kk]);
                for c in 0..k {
                    y[c * n + i] += a * x[c * n + j];
                }
            }
        }
    }

    /// Global dof of local row r of tet t.
    pub fn dof(&self, t: &[u32; 4], r: usize) -> usize {
        self.dof_of(t, r)
    }

    /// Global dof of local row r of an element with nodes `t` (any node count).
    pub fn dof_of(&self, t: &[u32], r: usize) -> usize {
        t[r / self.block] as usize * self.block + r % self.block
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The row-wise parallel product equals mul_vec bitwise (non-symmetric values of very
    /// different magnitudes, 1 and 3 threads).
    #[test]
    fn mul_vec_rows_is_bitwise_mul_vec() {
        let m =
            crate::generate::box_mesh([6, 5, 4], [1.0, 1.0, 1.0], crate::generate::HexSplit::Six);
        let p = Pattern::new(m.n_nodes(), &m.tets, 3);
        let vals: Vec<f64> = (0..p.nnz())
            .map(|k| {
                let x = (k * 7919) % 1000003;
                (x as f64 / 1000003.0 - 0.3) * 10f64.powi((x % 11) as i32 - 5)
            })
            .collect();
        let x: Vec<f64> = (0..p.n_dofs)
            .map(|i| ((i * 31) % 17) as f64 - 8.3)
            .collect();
        let mut y0 = vec![0.0; p.n_dofs];
        p.mul_vec(&vals, &x, &mut y0);
        let ts = p.transpose_slots();
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut y1 = vec![1.0; p.n_dofs];
            pool.install(|| {
                let vt = p.transpose_values(&vals, &ts);
                p.mul_vec_rows(&vt, &x, &mut y1)
            });
            assert!(y0.iter().zip(&y1).all(|(a, b)| a.to_bits() == b.to_bits()));
        }
    }

    #[test]
    fn slots_point_at_the_right_entries() {
        let tets = [[0u32, 1, 2, 3], [1, 2, 3, 4]];
        for block in [1, 3] {
            let p = Pattern::new(5, &tets, block);
            // nodes 0 and 4 are not coupled
            assert!(p.find(0, 4 * block).is_none());
            let ri = p.symbolic.row_idx();
            let cp = p.symbolic.col_ptr();
            for (e, t) in tets.iter().enumerate() {
                let s = p.slots(e);
                let n = p.n_local();
                for r in 0..n {
                    for c in 0..n {
                        let slot = s[r * n + c] as usize;
                        let (row, col) = (p.dof(t, r), p.dof(t, c));
                        assert_eq!(ri[slot], row);
                        assert!(cp[col] <= slot && slot < cp[col + 1]);
                        let (base, stride) = p.node_block(t[r / block], t[c / block]).unwrap();
                        assert_eq!(base + (c % block) * stride + r % block, slot);
                    }
                }
            }
        }
    }

    /// mul_block gives each column exactly mul_vec's result.
    #[test]
    fn mul_block_is_mul_vec_per_column() {
        let p = Pattern::new(5, &[[0u32, 1, 2, 3], [1, 2, 3, 4]], 3);
        let n = p.n_dofs;
        let vals: Vec<f64> = (0..p.nnz())
            .map(|i| ((i * 7 % 13) as f64 - 6.0) / 3.0)
            .collect();
        let x: Vec<f64> = (0..3 * n).map(|i| ((i * 5 % 11) as f64).sin()).collect();
        let mut y = vec![0.0; 3 * n];
        p.mul_block(&vals, &x, &mut y, 3);
        for c in 0..3 {
            let mut yc = vec![0.0; n];
            p.mul_vec(&vals, &x[c * n..(c + 1) * n], &mut yc);
            assert_eq!(&y[c * n..(c + 1) * n], &yc[..]);
        }
    }

    /// transpose_slots maps the stored (row, col) onto the stored (col, row).
    #[test]
    fn transpose_slots_swap_row_and_column() {
        let p = Pattern::new(5, &[[0u32, 1, 2, 3], [1, 2, 3, 4]], 3);
        let (cp, ri) = (p.symbolic.col_ptr(), p.symbolic.row_idx());
        let t = p.transpose_slots();
        for col in 0..p.n_dofs {
            for k in cp[col]..cp[col + 1] {
                let m = t[k];
                assert_eq!(ri[m], col);
                assert!(cp[ri[k]] <= m && m < cp[ri[k] + 1]);
                assert_eq!(t[m], k);
            }
        }
    }
}
