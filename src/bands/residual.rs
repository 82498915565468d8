//! Band rows of residual stores (`import --reference`): the relaxed value is
//! the height over the reference surface, so a band is put back on that
//! surface along its normals. A band with `approx` is the surface
//! `foot + value · normal`; a detail-only band stands on the form surface
//! `foot + approx · normal` with `dx dy dz = height · normal`.

/// The PLY vertex properties of a band of a residual store.
pub(super) fn props(approx: bool) -> Vec<String> {
    let names: &[&str] = if approx {
        &["x", "y", "z", "height"]
    } else {
        &["x", "y", "z", "dx", "dy", "dz", "height"]
    };
    names.iter().map(|s| s.to_string()).collect()
}

/// Appends the row of one vertex: `foot`, `normal` its reference point and
/// normal (store coordinates), `form` its approximation, `detail` the sum of
/// the band's detail levels.
pub(super) fn push_row(
    rows: &mut Vec<f64>,
    with_approx: bool,
    [foot, normal]: [&[f64]; 2],
    form: f64,
    detail: f64,
    origin: [f64; 3],
) {
    if with_approx {
        let v = form + detail;
        rows.extend((0..3).map(|c| foot[c] + v * normal[c] + origin[c]));
        rows.push(v);
    } else {
        rows.extend(form_point([foot, normal], form, origin));
        rows.extend((0..3).map(|c| detail * normal[c]));
        rows.push(detail);
    }
}

/// The form surface's point of a vertex, `foot + form · normal`, in input
/// coordinates: where its detail-only bands stand.
pub(super) fn form_point([foot, normal]: [&[f64]; 2], form: f64, origin: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|c| foot[c] + form * normal[c] + origin[c])
}
