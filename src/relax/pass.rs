//! One streamed pass of the level operator over a range of rows: pure row
//! gathers with a fixed summation order, so the result does not depend on how
//! rows are split between threads.

use crate::store::CsrParts;

/// Computes, for rows `r0..r0 + detail.len() / W`,
///
/// ```text
/// acc_i   = Σ_j w_ij (f_j − f_i)          (eq. 5 in difference form)
/// next_i  = f_i + step · acc_i
/// detail_i = −step · acc_i                  (= f_i − next_i, exactly)
/// ```
///
/// The difference form keeps precision when values are far from zero: the
/// sum is over small differences, never over large values. `next` and
/// `detail` are the rows' slices; `f` is the whole previous level.
/// A row without entries keeps its value (isolated or fixed vertices).
pub fn relax_rows<const W: usize>(
    csr: &CsrParts<'_>,
    f: &[f64],
    step: f64,
    r0: usize,
    next: &mut [f64],
    detail: &mut [f64],
) {
    let rows = next.len() / W;
    debug_assert_eq!(detail.len(), rows * W);
    let row_ptr = &csr.row_ptr[r0..r0 + rows + 1];
    // Rows as arrays: one bounds check per neighbour instead of W.
    let (fv, _) = f.as_chunks::<W>();
    let (next, _) = next.as_chunks_mut::<W>();
    let (detail, _) = detail.as_chunks_mut::<W>();
    for r in 0..rows {
        let (a, b) = (row_ptr[r] as usize, row_ptr[r + 1] as usize);
        let fi = fv[r0 + r];
        let mut acc = [0.0f64; W];
        for (&j, &w) in csr.cols[a..b].iter().zip(&csr.weights[a..b]) {
            let fj = fv[j as usize];
            for c in 0..W {
                acc[c] += w * (fj[c] - fi[c]);
            }
        }
        for c in 0..W {
            let d = step * acc[c];
            next[r][c] = fi[c] + d;
            detail[r][c] = -d;
        }
    }
}

/// `next = prev − detail`, the inverse of one level given its stored detail.
/// Bitwise equal to the `next` that [`relax_rows`] produced, because
/// `f − (−d)` and `f + d` round identically.
pub fn undo_rows(prev: &[f64], detail: &[f64], next: &mut [f64]) {
    for ((n, p), d) in next.iter_mut().zip(prev).zip(detail) {
        *n = p - d;
    }
}
