//! Element loops. Workers compute element matrices/vectors in parallel (rayon) for a chunk of tets;
//! then the chunk is scattered through the element-to-slot map in parallel too: each worker owns
//! the columns of a range of nodes (a contiguous range of the CSC value array and of the vector)
//! and adds, element after element in mesh order, only the entries of its own columns and rows.
//! Every entry therefore gets its contributions in the same order as in a serial assembly, so the
//! result is bitwise equal to it whatever the thread count (deal.II step-44 pattern, docs/style.md).
//!
//! P1 operators provided here:
//! * stiffness  K_ij = |T| grad N_i . D_e grad N_j   (D_e a per-element 3x3 tensor: anisotropic
//!   diffusion sigma_l f0 f0^T + sigma_t (I - f0 f0^T), or I for a Laplace problem),
//! * consistent mass M_ij = |T| (1 + delta_ij) / 20, lumped mass M_ii = |T| / 4,
//! * the vector (3 dofs/node) versions replicate each scalar entry on the 3x3 identity block.

use crate::p1::P1Geometry;
use crate::pattern::Pattern;
use rayon::prelude::*;

const CHUNK: usize = 2048;

/// Assemble a global matrix (values on `pattern`) and/or vector from per-element kernels.
/// `kernel(e, k_local, f_local)` gets zeroed buffers: `k_local` row-major n x n (n = 4 * block),
/// `f_local` of length n. Pass `mat = None` or `vec = None` to skip either. The first kernel error
/// aborts the assembly and is returned.
pub fn assemble<E: Send>(
    pattern: &Pattern,
    tets: &[[u32; 4]],
    mat: Option<&mut [f64]>,
    vec: Option<&mut [f64]>,
    kernel: impl Fn(usize, &mut [f64], &mut [f64]) -> Result<(), E> + Sync,
) -> Result<(), E> {
    assemble_elements(pattern, tets, mat, vec, kernel)
}

/// [`assemble`] for elements with N nodes each (e.g. the 10-node tets of [`crate::p2`]) on a
/// pattern built by [`Pattern::with_elements`] for the same elements.
pub fn assemble_elements<const N: usize, E: Send>(
    pattern: &Pattern,
    tets: &[[u32; N]],
    mut mat: Option<&mut [f64]>,
    mut vec: Option<&mut [f64]>,
    kernel: impl Fn(usize, &mut [f64], &mut [f64]) -> Result<(), E> + Sync,
) -> Result<(), E> {
    let n = pattern.n_local();
    let nn = n * n;
    if let Some(m) = mat.as_deref_mut() {
        m.iter_mut().for_each(|v| *v = 0.0);
    }
    if let Some(v) = vec.as_deref_mut() {
        v.iter_mut().for_each(|x| *x = 0.0);
    }
    let want_mat = mat.is_some();
    // one node range per worker for the scatter (one range, i.e. serial, on one thread)
    let split = pattern.node_split(rayon::current_num_threads());
    let mut kbuf = vec![0.0; if want_mat { CHUNK * nn } else { 0 }];
    let mut fbuf = vec![0.0; CHUNK * n];
    let mut start = 0;
    while start < tets.len() {
        let end = (start + CHUNK).min(tets.len());
        let m = end - start;
        let res: Result<(), E> = if want_mat {
            kbuf[..m * nn]
                .par_chunks_mut(nn)
                .zip(fbuf[..m * n].par_chunks_mut(n))
                .enumerate()
                .try_for_each(|(i, (k, f))| {
                    k.iter_mut().for_each(|v| *v = 0.0);
                    f.iter_mut().for_each(|v| *v = 0.0);
                    kernel(start + i, k, f)
                })
        } else {
            fbuf[..m * n]
                .par_chunks_mut(n)
                .enumerate()
                .try_for_each_init(
                    || vec![0.0; nn],
                    |k, (i, f)| {
                        k.iter_mut().for_each(|v| *v = 0.0);
                        f.iter_mut().for_each(|v| *v = 0.0);
                        kernel(start + i, k, f)
                    },
                )
        };
        res?;
        scatter(
            pattern,
            &tets[start..end],
            start,
            &split,
            mat.as_deref_mut(),
            vec.as_deref_mut(),
            &kbuf,
            &fbuf,
        );
        start = end;
    }
    Ok(())
}

/// Add the element matrices `kbuf` (row-major n x n each) and vectors `fbuf` of the elements
/// `tets` (global numbers from `first`) into `mat` and `vec`, one part of the node range `split`
/// per worker: part q adds the entries of the columns (matrix) and rows (vector) of its nodes
/// split[q]..split[q + 1], elements in order.
#[allow(clippy::too_many_arguments)]
fn scatter<const N: usize>(
    pattern: &Pattern,
    tets: &[[u32; N]],
    first: usize,
    split: &[usize],
    mat: Option<&mut [f64]>,
    vec: Option<&mut [f64]>,
    kbuf: &[f64],
    fbuf: &[f64],
) {
    let n = pattern.n_local();
    let nn = n * n;
    let blk = pattern.block;
    // the disjoint pieces of mat and vec of each part, with their offsets
    let parts = split.len() - 1;
    let mut mats: Vec<Option<&mut [f64]>> = Vec::with_capacity(parts);
    let mut vecs: Vec<Option<&mut [f64]>> = Vec::with_capacity(parts);
    let mut rest_m = mat;
    let mut rest_v = vec;
    for q in 0..parts {
        let (s0, s1) = (pattern.node_slot(split[q]), pattern.node_slot(split[q + 1]));
        mats.push(rest_m.take().map(|m| {
            let (a, b) = m.split_at_mut(s1 - s0);
            rest_m = Some(b);
            a
        }));
        let (d0, d1) = (blk * split[q], blk * split[q + 1]);
        vecs.push(rest_v.take().map(|v| {
            let (a, b) = v.split_at_mut(d1 - d0);
            rest_v = Some(b);
            a
        }));
    }
    let work = |q: usize, mv: Option<&mut [f64]>, vv: Option<&mut [f64]>| {
        let (n0, n1) = (split[q] as u32, split[q + 1] as u32);
        let s0 = pattern.node_slot(split[q]);
        let d0 = blk * split[q];
        let (mut mv, mut vv) = (mv, vv);
        for (i, t) in tets.iter().enumerate() {
            let mine = |a: usize| t[a] >= n0 && t[a] < n1;
            if !(0..N).any(mine) {
                continue;
            }
            if let Some(mv) = mv.as_deref_mut() {
                let s = pattern.slots(first + i);
                let k = &kbuf[i * nn..(i + 1) * nn];
                for b in (0..N).filter(|&b| mine(b)) {
                    for r in 0..n {
                        for c in b * blk..(b + 1) * blk {
                            mv[s[r * n + c] as usize - s0] += k[r * n + c];
                        }
                    }
                }
            }
            if let Some(vv) = vv.as_deref_mut() {
                for a in (0..N).filter(|&a| mine(a)) {
                    for c in 0..blk {
                        vv[t[a] as usize * blk + c - d0] += fbuf[i * n + a * blk + c];
                    }
                }
            }
        }
    };
    if parts == 1 {
        let (m, v) = (mats.pop().unwrap(), vecs.pop().unwrap());
        work(0, m, v);
        return;
    }
    mats.into_par_iter()
        .zip(vecs)
        .enumerate()
        .for_each(|(q, (m, v))| work(q, m, v));
}

/// P1 stiffness with per-element tensor `d(e)` (symmetric 3x3), scalar pattern (block 1).
pub fn stiffness(
    pattern: &Pattern,
    tets: &[[u32; 4]],
    geo: &P1Geometry,
    d: impl Fn(usize) -> [[f64; 3]; 3] + Sync,
) -> Vec<f64> {
    assert_eq!(pattern.block, 1);
    let mut vals = pattern.zeros();
    let r: Result<(), ()> = assemble(pattern, tets, Some(&mut vals), None, |e, k, _| {
        let g = &geo.grads[e];
        let v = geo.volumes[e];
        let de = d(e);
        for i in 0..4 {
            let dgi = [
                de[0][0] * g[i][0] + de[0][1] * g[i][1] + de[0][2] * g[i][2],
                de[1][0] * g[i][0] + de[1][1] * g[i][1] + de[1][2] * g[i][2],
                de[2][0] * g[i][0] + de[2][1] * g[i][1] + de[2][2] * g[i][2],
            ];
            for j in 0..4 {
                k[i * 4 + j] = v * (dgi[0] * g[j][0] + dgi[1] * g[j][1] + dgi[2] * g[j][2]);
            }
        }
        Ok(())
    });
    r.unwrap();
    vals
}

/// Consistent P1 mass matrix times `density(e)`, on a pattern with any block size (identity blocks).
pub fn mass_consistent(
    pattern: &Pattern,
    tets: &[[u32; 4]],
    geo: &P1Geometry,
    density: impl Fn(usize) -> f64 + Sync,
) -> Vec<f64> {
    let b = pattern.block;
    let n = pattern.n_local();
    let mut vals = pattern.zeros();
    let r: Result<(), ()> = assemble(pattern, tets, Some(&mut vals), None, |e, k, _| {
        let m = geo.volumes[e] * density(e) / 20.0;
        for i in 0..4 {
            for j in 0..4 {
                let v = if i == j { 2.0 * m } else { m };
                for c in 0..b {
                    k[(i * b + c) * n + j * b + c] = v;
                }
            }
        }
        Ok(())
    });
    r.unwrap();
    vals
}

/// Lumped (row-sum) P1 mass per node: sum over tets of |T| density / 4.
pub fn mass_lumped(
    n_nodes: usize,
    tets: &[[u32; 4]],
    geo: &P1Geometry,
    density: impl Fn(usize) -> f64,
) -> Vec<f64> {
    let mut m = vec![0.0; n_nodes];
    for (e, t) in tets.iter().enumerate() {
        let v = geo.volumes[e] * density(e) / 4.0;
        for &a in t {
            m[a as usize] += v;
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::box_mesh;

    /// The parallel scatter adds every entry's contributions in mesh order: bitwise equal to a
    /// plain serial loop over the elements (written out here), on 1, 2 and 3 threads, for a
    /// matrix and a vector with 3 dofs per node and more elements than one chunk.
    #[test]
    fn parallel_scatter_is_bitwise_serial() {
        let mesh = box_mesh(
            [14, 12, 10],
            [1.0, 0.9, 0.8],
            crate::generate::HexSplit::Six,
        );
        assert!(mesh.tets.len() > CHUNK);
        let p = Pattern::new(mesh.n_nodes(), &mesh.tets, 3);
        let n = p.n_local();
        // entries of different magnitudes, so that the order of the additions shows
        let val = |e: usize, r: usize, c: usize| {
            let x = (e * 7919 + r * 104729 + c * 1299709) % 1000003;
            (x as f64 / 1000003.0 - 0.5) * 10f64.powi((x % 13) as i32 - 6)
        };
        let kernel = |e: usize, k: &mut [f64], f: &mut [f64]| {
            for r in 0..n {
                f[r] = val(e, r, n);
                for c in 0..n {
                    k[r * n + c] = val(e, r, c);
                }
            }
            Ok::<(), ()>(())
        };
        let mut m_ref = p.zeros();
        let mut v_ref = vec![0.0; p.n_dofs];
        for (e, t) in mesh.tets.iter().enumerate() {
            let s = p.slots(e);
            for r in 0..n {
                v_ref[p.dof(t, r)] += val(e, r, n);
                for c in 0..n {
                    m_ref[s[r * n + c] as usize] += val(e, r, c);
                }
            }
        }
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let (mut m, mut v) = (p.zeros(), vec![1.0; p.n_dofs]);
            pool.install(|| assemble(&p, &mesh.tets, Some(&mut m), Some(&mut v), kernel))
                .unwrap();
            assert!(
                m.iter()
                    .zip(&m_ref)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "matrix, {threads} threads"
            );
            assert!(
                v.iter()
                    .zip(&v_ref)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "vector, {threads} threads"
            );
            let mut v2 = vec![0.0; p.n_dofs];
            pool.install(|| assemble(&p, &mesh.tets, None, Some(&mut v2), kernel))
                .unwrap();
            assert!(
                v2.iter()
                    .zip(&v_ref)
                    .all(|(a, b)| a.to_bits() == b.to_bits())
            );
        }
    }

    #[test]
    fn stiffness_annihilates_constants_and_mass_sums_to_volume() {
        let mesh = box_mesh([3, 2, 2], [1.0, 0.5, 0.7], crate::generate::HexSplit::Six);
        let geo = P1Geometry::new(&mesh).unwrap();
        let p = Pattern::new(mesh.n_nodes(), &mesh.tets, 1);
        let k = stiffness(&p, &mesh.tets, &geo, |_| {
            [[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 3.0]]
        });
        let ones = vec![1.0; p.n_dofs];
        let mut y = vec![0.0; p.n_dofs];
        p.mul_vec(&k, &ones, &mut y);
        assert!(y.iter().all(|v| v.abs() < 1e-12));
        // energy of u = x: integral of D_00 over the box = 1 * volume
        let x: Vec<f64> = mesh.nodes.iter().map(|q| q[0]).collect();
        p.mul_vec(&k, &x, &mut y);
        let e: f64 = x.iter().zip(&y).map(|(a, b)| a * b).sum();
        assert!((e - 0.35).abs() < 1e-12, "{e}");
        let m = mass_consistent(&p, &mesh.tets, &geo, |_| 2.0);
        p.mul_vec(&m, &ones, &mut y);
        let total: f64 = y.iter().sum();
        assert!((total - 0.7).abs() < 1e-12);
        let ml = mass_lumped(mesh.n_nodes(), &mesh.tets, &geo, |_| 2.0);
        assert!((ml.iter().sum::<f64>() - 0.7).abs() < 1e-12);
        // vector mass: total mass per component
        let p3 = Pattern::new(mesh.n_nodes(), &mesh.tets, 3);
        let m3 = mass_consistent(&p3, &mesh.tets, &geo, |_| 2.0);
        let ex: Vec<f64> = (0..p3.n_dofs)
            .map(|i| if i % 3 == 1 { 1.0 } else { 0.0 })
            .collect();
        let mut y3 = vec![0.0; p3.n_dofs];
        p3.mul_vec(&m3, &ex, &mut y3);
        let t: f64 = y3.iter().zip(&ex).map(|(a, b)| a * b).sum();
        assert!((t - 0.7).abs() < 1e-12);
    }
}
