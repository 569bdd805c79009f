//! The self-contained HTML report: one file, no external resources (styles inline, plots as
//! inline SVG, pictures as PNG data URIs), so it opens offline and can be mailed or archived.
//!
//! This file only lays out what the caller computed ([`Report`]); it knows nothing of meshes
//! or the cache, which keeps it testable on hand-made input.

use base64::Engine as _;
use std::fmt::Write as _;

/// Escapes text for HTML element content and attribute values.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// A table: a caption, column heads and rows of already formatted cells.
#[derive(Debug, Clone, Default)]
pub struct Table {
    /// The `id` attribute (for tests and links).
    pub id: String,
    pub caption: String,
    pub head: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

/// A PNG picture with a caption.
#[derive(Debug, Clone)]
pub struct Picture {
    pub caption: String,
    pub png: Vec<u8>,
}

/// One section of the report: a heading, a paragraph, then tables, an inline SVG and pictures,
/// in that order.
#[derive(Debug, Clone, Default)]
pub struct Section {
    pub id: String,
    pub title: String,
    pub text: String,
    pub tables: Vec<Table>,
    /// An SVG document to embed inline (its `<?xml ...?>` prologue, if any, is dropped).
    pub svg: Option<String>,
    pub pictures: Vec<Picture>,
    /// Tables shown collapsed (long per-edge lists).
    pub details: Vec<Table>,
}

/// The whole report.
#[derive(Debug, Clone, Default)]
pub struct Report {
    pub title: String,
    /// `(label, value)` lines under the title: pipeline, collection, date, version...
    pub facts: Vec<(String, String)>,
    pub sections: Vec<Section>,
}

const STYLE: &str = "body{font-family:system-ui,-apple-system,'Segoe UI',Helvetica,Arial,sans-serif;\
margin:2em auto;max-width:1200px;color:#1d232a;background:#fff;padding:0 1em}\
h1{font-size:1.7em;margin-bottom:.2em}h2{border-bottom:2px solid #d0d7de;padding-bottom:.2em;margin-top:1.6em}\
dl.facts{display:grid;grid-template-columns:max-content auto;gap:.15em 1em;color:#444}\
dl.facts dt{font-weight:600}dl.facts dd{margin:0}\
table{border-collapse:collapse;margin:.8em 0;font-size:.92em}\
caption{text-align:left;font-weight:600;padding:.3em 0}\
th,td{border:1px solid #d0d7de;padding:.25em .6em}th{background:#f3f5f7}\
td.num{text-align:right;font-variant-numeric:tabular-nums}\
tbody tr:nth-child(even){background:#fafbfc}\
figure{display:inline-block;margin:.5em 1em .5em 0;vertical-align:top;width:calc(50% - 1.2em)}\
figure img{border:1px solid #d0d7de;width:100%;height:auto}figcaption{font-size:.88em;color:#444}\
.plot svg{max-width:100%;height:auto}details{margin:.6em 0}summary{cursor:pointer;font-weight:600}";

fn is_number(s: &str) -> bool {
    !s.is_empty() && s.parse::<f64>().is_ok()
}

fn write_table(out: &mut String, t: &Table) {
    let _ = write!(out, "<table id=\"{}\">", escape(&t.id));
    if !t.caption.is_empty() {
        let _ = write!(out, "<caption>{}</caption>", escape(&t.caption));
    }
    out.push_str("<thead><tr>");
    for h in &t.head {
        let _ = write!(out, "<th>{}</th>", escape(h));
    }
    out.push_str("</tr></thead><tbody>");
    for r in &t.rows {
        out.push_str("<tr>");
        for c in r {
            if is_number(c) {
                let _ = write!(out, "<td class=\"num\">{}</td>", escape(c));
            } else {
                let _ = write!(out, "<td>{}</td>", escape(c));
            }
        }
        out.push_str("</tr>");
    }
    out.push_str("</tbody></table>\n");
}

/// Drops an XML prologue / doctype so the SVG can sit inside HTML.
fn inline_svg(svg: &str) -> &str {
    svg.find("<svg").map_or(svg, |i| &svg[i..])
}

/// Renders the report as one HTML document.
pub fn render(r: &Report) -> String {
    let mut out = String::new();
    let _ = write!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\
<title>{}</title><style>{STYLE}</style></head><body>\n<h1>{}</h1>\n",
        escape(&r.title),
        escape(&r.title)
    );
    if !r.facts.is_empty() {
        out.push_str("<dl class=\"facts\">");
        for (k, v) in &r.facts {
            let _ = write!(out, "<dt>{}</dt><dd>{}</dd>", escape(k), escape(v));
        }
        out.push_str("</dl>\n");
    }
    for s in &r.sections {
        let _ = writeln!(
            out,
            "<section id=\"{}\"><h2>{}</h2>",
            escape(&s.id),
            escape(&s.title)
        );
        if !s.text.is_empty() {
            let _ = writeln!(out, "<p>{}</p>", escape(&s.text));
        }
        for t in &s.tables {
            write_table(&mut out, t);
        }
        if let Some(svg) = &s.svg {
            let _ = writeln!(out, "<div class=\"plot\">{}</div>", inline_svg(svg));
        }
        for p in &s.pictures {
            let data = base64::engine::general_purpose::STANDARD.encode(&p.png);
            let _ = writeln!(
                out,
                "<figure><img alt=\"{}\" src=\"data:image/png;base64,{data}\"><figcaption>{}</figcaption></figure>",
                escape(&p.caption),
                escape(&p.caption)
            );
        }
        for t in &s.details {
            let _ = write!(out, "<details><summary>{}</summary>", escape(&t.caption));
            write_table(&mut out, t);
            out.push_str("</details>\n");
        }
        out.push_str("</section>\n");
    }
    out.push_str("</body></html>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_is_escaped_everywhere() {
        let r = Report {
            title: "a <b> & \"c\"".into(),
            facts: vec![("k<".into(), "v&".into())],
            sections: vec![Section {
                id: "s".into(),
                title: "<script>".into(),
                tables: vec![Table {
                    id: "t".into(),
                    caption: "x".into(),
                    head: vec!["<h>".into()],
                    rows: vec![vec!["1.5".into()], vec!["'q'".into()]],
                }],
                ..Default::default()
            }],
        };
        let html = render(&r);
        assert!(!html.contains("<script>"));
        assert!(html.contains("a &lt;b&gt; &amp; &quot;c&quot;"));
        assert!(html.contains("<td class=\"num\">1.5</td>"));
        assert!(html.contains("<td>&#39;q&#39;</td>"));
        assert!(html.contains("<th>&lt;h&gt;</th>"));
    }

    #[test]
    fn pictures_are_data_uris_and_svg_is_inline() {
        let r = Report {
            title: "t".into(),
            sections: vec![Section {
                id: "p".into(),
                title: "p".into(),
                svg: Some("<?xml version=\"1.0\"?>\n<svg width=\"2\"></svg>".into()),
                pictures: vec![Picture {
                    caption: "c".into(),
                    png: vec![0x89, b'P', b'N', b'G'],
                }],
                ..Default::default()
            }],
            ..Default::default()
        };
        let html = render(&r);
        assert!(html.contains("<div class=\"plot\"><svg width=\"2\"></svg></div>"));
        assert!(!html.contains("<?xml"));
        assert!(html.contains("src=\"data:image/png;base64,iVBORw==\""));
        assert!(!html.contains("http://") && !html.contains("https://"));
    }
}
