//! The paper's results-table layouts, as plain text.

use std::collections::BTreeMap;

use hopgpu::metrics::keys;

/// One value, or "-" where it is undefined (NaN), as the paper prints missing entries.
fn num(v: Option<&f64>) -> String {
    match v {
        Some(x) if !x.is_nan() => format!("{x:.1}"),
        _ => "-".to_string(),
    }
}

fn pair(a: Option<&f64>, b: Option<&f64>) -> String {
    format!("{} / {}", num(a), num(b))
}

fn sa(key: &str) -> String {
    format!("{key}{}", keys::SYMMETRY_AWARE_SUFFIX)
}

/// Renders a table with a row of column groups above the headers.
fn render(title: &str, groups: &[(&str, usize)], headers: &[&str], rows: &[Vec<String>]) -> String {
    let ncol = headers.len();
    let mut width: Vec<usize> = headers.iter().map(|h| h.chars().count()).collect();
    for r in rows {
        for (w, c) in width.iter_mut().zip(r) {
            *w = (*w).max(c.chars().count());
        }
    }
    // Widen the last column of a group whose label is wider than its columns.
    let mut col = 1;
    for (label, n) in groups {
        let span: usize = width[col..col + n].iter().sum::<usize>() + 3 * (n - 1);
        let need = label.chars().count();
        if need > span {
            width[col + n - 1] += need - span;
        }
        col += n;
    }
    let line = |cells: &[String]| {
        let body: Vec<String> = cells
            .iter()
            .zip(&width)
            .map(|(c, w)| format!(" {c:<w$} ", w = *w))
            .collect();
        format!("|{}|\n", body.join("|"))
    };
    let rule = format!(
        "+{}+\n",
        width
            .iter()
            .map(|w| "-".repeat(w + 2))
            .collect::<Vec<_>>()
            .join("+")
    );
    let mut out = format!("{title}\n{rule}");
    let mut cells = vec![String::new()];
    let mut col = 1;
    for (label, n) in groups {
        let span: usize = width[col..col + n].iter().sum::<usize>() + 3 * (n - 1);
        cells.push(format!("{label:^span$}"));
        col += n;
    }
    // Group cells span several columns: draw them with their own widths.
    let mut g = format!("| {:<w$} |", "", w = width[0]);
    for c in &cells[1..] {
        g.push_str(&format!(" {c} |"));
    }
    out.push_str(&g);
    out.push('\n');
    debug_assert_eq!(ncol, width.len());
    out.push_str(&line(
        &headers.iter().map(|h| h.to_string()).collect::<Vec<_>>(),
    ));
    out.push_str(&rule);
    for r in rows {
        out.push_str(&line(r));
    }
    out.push_str(&rule);
    out
}

const GROUPS: [(&str, usize); 4] = [
    ("Contact and Relative Positions", 2),
    ("Motion", 2),
    ("Hand", 1),
    ("Object", 3),
];

/// The ARCTIC table (main paper, Table "ARCTIC (Egocentric; in-lab)"): standard metrics.
pub fn arctic(rows: &[(String, BTreeMap<String, f64>)]) -> String {
    let headers = [
        "Method",
        "CDev [mm]",
        "MRRPE rl/ro [mm]",
        "MDev [mm]",
        "ACC h/o [m/s^2]",
        "MPJPE [mm]",
        "AAE [deg]",
        "SR@0.05 [%]",
        "Cls [%]",
    ];
    let body: Vec<Vec<String>> = rows
        .iter()
        .map(|(name, m)| {
            vec![
                name.clone(),
                num(m.get(keys::CDEV)),
                pair(m.get(keys::MRRPE_RL), m.get(keys::MRRPE_RO)),
                num(m.get(keys::MDEV)),
                pair(m.get(keys::ACC_H), m.get(keys::ACC_O)),
                num(m.get(keys::MPJPE)),
                num(m.get(keys::AAE)),
                num(m.get(keys::SR_05)),
                num(m.get(keys::CLS)),
            ]
        })
        .collect();
    render("ARCTIC layout (standard metrics)", &GROUPS, &headers, &body)
}

/// The EPIC-Contact table: symmetry-aware CDev, MDev, ACC_o and SR (for the sequences
/// evaluated as symmetric), MRRPE_ro, no AAE, SR@0.1 added.
pub fn epic(rows: &[(String, BTreeMap<String, f64>)]) -> String {
    let headers = [
        "Method",
        "CDev [mm]",
        "MRRPE ro [mm]",
        "MDev [mm]",
        "ACC h/o [m/s^2]",
        "MPJPE [mm]",
        "SR@0.05 [%]",
        "SR@0.1 [%]",
        "Cls [%]",
    ];
    let body: Vec<Vec<String>> = rows
        .iter()
        .map(|(name, m)| {
            vec![
                name.clone(),
                num(m.get(&sa(keys::CDEV))),
                num(m.get(keys::MRRPE_RO)),
                num(m.get(&sa(keys::MDEV))),
                pair(m.get(keys::ACC_H), m.get(&sa(keys::ACC_O))),
                num(m.get(keys::MPJPE)),
                num(m.get(&sa(keys::SR_05))),
                num(m.get(&sa(keys::SR_10))),
                num(m.get(keys::CLS)),
            ]
        })
        .collect();
    render(
        "EPIC-Contact layout (symmetry-aware protocol)",
        &GROUPS,
        &headers,
        &body,
    )
}

/// The supplementary's extra numbers: pose L2 error, MRRPE of the left hand, penetration.
pub fn extras(m: &BTreeMap<String, f64>) -> String {
    let pen = match (m.get(keys::PEN_DEPTH), m.get(keys::PEN_VOLUME)) {
        (Some(d), Some(v)) => format!(
            "max depth {} mm, volume {} cm^3",
            num(Some(d)),
            num(Some(v))
        ),
        _ => "pending (computed by the GPU kernels; not available in this build)".to_string(),
    };
    format!(
        "Pose L2 error (object, unaligned): {} mm\nMRRPE lo (left wrist -> object root, not in ARCTIC): {} mm\nPenetration: {pen}\n",
        num(m.get(keys::POSE_L2)),
        num(m.get(keys::MRRPE_LO)),
    )
}
