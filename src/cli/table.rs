//! Terminal and CSV renderings of an evaluation, shared by `run`, `eval` and the report.

use crate::evaluation::RunEvaluation;
use std::fmt::Write as _;

fn cell(v: Option<f64>) -> String {
    v.map_or("-".to_string(), |v| format!("{v:.5}"))
}

/// One row per method: mean error (diameter, √area), flip rate, cycle error, edge count.
pub fn methods_table(e: &RunEvaluation) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "  {:<20} {:>12} {:>12} {:>10} {:>12} {:>7} {:>16}",
        "method", "err/diam", "err/sqrtA", "flips", "cycle err", "edges", "vs pairwise +/-"
    );
    for (name, m) in &e.methods {
        let versus = m
            .versus_pairwise
            .as_ref()
            .map_or(String::new(), |c| format!("{}/{}", c.better, c.worse));
        let _ = writeln!(
            t,
            "  {:<20} {:>12} {:>12} {:>10} {:>12} {:>7} {:>16}",
            name,
            cell(m.mean_error_diameter),
            cell(m.mean_error_sqrt_area),
            cell(m.flip_rate),
            cell(m.cycle_error),
            m.edges.len(),
            versus
        );
    }
    t
}

/// A CSV field: quoted when it holds a comma, quote or line break (RFC 4180).
fn field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn num(v: Option<f64>) -> String {
    v.map_or(String::new(), |v| format!("{v}"))
}

/// `method,mean_error_diameter,mean_error_sqrt_area,flip_rate,cycle_error,cycles,
/// basis_cycle_error,basis_cycles,edges,edges_better,edges_worse,edges_same,worst_increase`
/// (the last four against `pairwise`, empty for it).
pub fn methods_csv(e: &RunEvaluation) -> String {
    let mut t = String::from(
        "method,mean_error_diameter,mean_error_sqrt_area,flip_rate,cycle_error,cycles,basis_cycle_error,basis_cycles,edges,edges_better,edges_worse,edges_same,worst_increase\n",
    );
    for (name, m) in &e.methods {
        let v = m.versus_pairwise.as_ref();
        let count = |f: fn(&crate::evaluation::EdgeComparison) -> usize| {
            v.map_or(String::new(), |c| f(c).to_string())
        };
        let _ = writeln!(
            t,
            "{},{},{},{},{},{},{},{},{},{},{},{},{}",
            field(name),
            num(m.mean_error_diameter),
            num(m.mean_error_sqrt_area),
            num(m.flip_rate),
            num(m.cycle_error),
            m.cycles,
            num(m.basis_cycle_error),
            m.basis_cycle_errors.len(),
            m.edges.len(),
            count(|c| c.better),
            count(|c| c.worse),
            count(|c| c.same),
            num(v.map(|c| c.worst_increase))
        );
    }
    t
}

/// `method,source,target,mean_error_diameter,mean_error_sqrt_area,flip_rate`: one row per edge.
pub fn edges_csv(e: &RunEvaluation) -> String {
    let mut t =
        String::from("method,source,target,mean_error_diameter,mean_error_sqrt_area,flip_rate\n");
    for (name, m) in &e.methods {
        for ed in &m.edges {
            let _ = writeln!(
                t,
                "{},{},{},{},{},{}",
                field(name),
                field(&ed.source),
                field(&ed.target),
                num(ed.mean_error_diameter),
                num(ed.mean_error_sqrt_area),
                num(ed.flip_rate)
            );
        }
    }
    t
}

/// `method,first,second,third,cycle_error`: one row per directed 3-cycle.
pub fn cycles_csv(e: &RunEvaluation) -> String {
    let mut t = String::from("method,first,second,third,cycle_error\n");
    for (name, m) in &e.methods {
        for c in &m.cycle_errors {
            let _ = writeln!(
                t,
                "{},{},{},{},{}",
                field(name),
                field(&c.shapes[0]),
                field(&c.shapes[1]),
                field(&c.shapes[2]),
                c.error
            );
        }
    }
    t
}

/// `radius,<method>,<method>,...`: the CQC curves, one column per method with ground truth.
pub fn cqc_csv(e: &RunEvaluation) -> String {
    let with: Vec<(&String, &Vec<f64>)> = e
        .methods
        .iter()
        .filter_map(|(n, m)| m.cqc.as_ref().map(|c| (n, c)))
        .collect();
    let mut t = String::from("radius");
    for (n, _) in &with {
        t.push(',');
        t.push_str(&field(n));
    }
    t.push('\n');
    for (r, radius) in e.cqc_thresholds.iter().enumerate() {
        t.push_str(&format!("{radius}"));
        for (_, c) in &with {
            let _ = write!(t, ",{}", c[r]);
        }
        t.push('\n');
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_with_separators_are_quoted() {
        assert_eq!(field("tr_reg_000"), "tr_reg_000");
        assert_eq!(field("a,b"), "\"a,b\"");
        assert_eq!(field("say \"hi\""), "\"say \"\"hi\"\"\"");
    }
}
