//! How compressible a store's CSR is in memory (exact f32 weights, i16 column deltas).
use meshbands::store::Store;
fn main() {
    let root = std::env::args().nth(1).expect("STORE");
    let store = Store::open(std::path::Path::new(&root)).unwrap();
    let csr = store.csr().unwrap();
    let n = csr.row_ptr().len() - 1;
    let nnz = csr.cols().len();
    let f32ok = csr
        .weights()
        .iter()
        .filter(|&&w| (w as f32) as f64 == w)
        .count();
    let mut d16 = 0usize;
    let mut hist = std::collections::BTreeMap::new();
    for r in 0..n {
        let (a, b) = (csr.row_ptr()[r] as usize, csr.row_ptr()[r + 1] as usize);
        *hist.entry(b - a).or_insert(0usize) += 1;
        for &j in &csr.cols()[a..b] {
            let d = j as i64 - r as i64;
            if d >= i16::MIN as i64 && d <= i16::MAX as i64 {
                d16 += 1;
            }
        }
    }
    let mut ws: Vec<u64> = csr.weights().iter().map(|w| w.to_bits()).collect();
    ws.sort_unstable();
    ws.dedup();
    println!(
        "rows {n} nnz {nnz} f32-exact {:.4} i16-delta {:.4} distinct weights {} row lengths {hist:?}",
        f32ok as f64 / nnz as f64,
        d16 as f64 / nnz as f64,
        ws.len()
    );
}
