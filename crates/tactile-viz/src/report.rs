//! The model report: one self-contained HTML page (pictures inline as PNG data URIs, no
//! outside resources): the architecture table, the evaluation, the plots and a few saliency
//! maps.
//!
//! The page checks itself once loaded: an inline script counts the pictures the browser
//! decoded and writes "N of M figures shown" into `#render-check` (and `data-figures-shown`
//! on `<body>`), which the Chromium test asserts on.

use base64::Engine;
use tactile_model::{ArchTable, Evaluation, ModelInfo};

use crate::figures::Figure;
use crate::Result;

/// What goes into a report.
pub struct Report<'a> {
    /// The model file as the user named it.
    pub model_name: String,
    pub info: &'a ModelInfo,
    pub table: &'a ArchTable,
    /// The dataset file and split evaluated on.
    pub data_name: String,
    pub split: String,
    pub evaluation: &'a Evaluation,
    /// Plots (confusion or ROC, training curves).
    pub plots: Vec<Figure>,
    /// Saliency figures.
    pub saliency: Vec<Figure>,
}

/// `&`, `<`, `>`, `"` and `'` escaped.
pub fn escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            _ => o.push(c),
        }
    }
    o
}

fn figure_html(f: &Figure, kind: &str) -> Result<String> {
    let png = f.image.to_png()?;
    let b64 = base64::engine::general_purpose::STANDARD.encode(png);
    Ok(format!(
        "<figure class=\"{kind}\" id=\"fig-{id}\"><img alt=\"{alt}\" width=\"{w}\" height=\"{h}\" src=\"data:image/png;base64,{b64}\"><figcaption>{cap}</figcaption></figure>\n",
        id = escape(&f.name),
        alt = escape(&f.caption),
        w = f.image.width,
        h = f.image.height,
        cap = escape(&f.caption),
    ))
}

fn shape(s: (usize, usize, usize)) -> String {
    format!("{}×{}×{}", s.0, s.1, s.2)
}

impl Report<'_> {
    /// The page.
    pub fn to_html(&self) -> Result<String> {
        let mut h = String::new();
        h.push_str("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\n");
        h.push_str(&format!(
            "<title>tactile model report: {}</title>\n",
            escape(&self.model_name)
        ));
        h.push_str(
            "<style>body{font-family:sans-serif;margin:2em;max-width:1200px;color:#222}\
             table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:3px 8px;text-align:left}\
             th{background:#f0f0f4}td.n{text-align:right;font-variant-numeric:tabular-nums}\
             figure{margin:1.5em 0}figcaption{color:#555;font-size:90%;max-width:1100px}\
             img{max-width:100%;height:auto;border:1px solid #eee}\
             #render-check{color:#888;font-size:85%}</style>\n</head>\n<body>\n",
        );
        h.push_str(&format!(
            "<h1>Model report: <code>{}</code></h1>\n",
            escape(&self.model_name)
        ));
        self.model_section(&mut h);
        self.architecture_section(&mut h);
        self.evaluation_section(&mut h);
        h.push_str("</section>\n<section id=\"plots\"><h2>Plots</h2>\n");
        for f in &self.plots {
            h.push_str(&figure_html(f, "plot")?);
        }
        h.push_str("</section>\n<section id=\"saliency\"><h2>Saliency (Grad-CAM++, last convolution layer)</h2>\n\
                     <p>Left: the frame's taxel force magnitudes. Middle: Grad-CAM++, blue (low) to red (high). \
                     Right: guided Grad-CAM++, grey where the network does not look, colour (x, y, z as red, green, blue) where it does.</p>\n");
        for f in &self.saliency {
            h.push_str(&figure_html(f, "saliency")?);
        }
        h.push_str("</section>\n<p id=\"render-check\">figures not checked (scripts off)</p>\n");
        h.push_str(
            "<script>window.addEventListener('load',function(){var im=document.images,n=0;\
             for(var i=0;i<im.length;i++){if(im[i].complete&&im[i].naturalWidth>0)n++;}\
             document.body.dataset.figuresShown=n;document.body.dataset.figures=im.length;\
             document.getElementById('render-check').textContent=n+' of '+im.length+' figures shown';});</script>\n",
        );
        h.push_str("</body></html>\n");
        Ok(h)
    }

    /// The model's facts.
    fn model_section(&self, h: &mut String) {
        let info = self.info;
        h.push_str("<section id=\"model\"><h2>Model</h2><table>\n");
        let rows: Vec<(&str, String)> = vec![
            ("architecture", info.arch.to_string()),
            ("task", info.task.to_string()),
            ("outputs", info.labels.len().to_string()),
            (
                "layout",
                format!("{} ({})", info.layout_name, info.layout_hash),
            ),
            ("trained on", info.dataset.clone()),
            ("seed", info.seed.to_string()),
            ("epochs", info.epochs.to_string()),
            (
                "transferred from",
                info.transfer_from.clone().unwrap_or_else(|| "-".into()),
            ),
            ("parameters", self.table.params.to_string()),
        ];
        for (k, v) in rows {
            h.push_str(&format!("<tr><th>{k}</th><td>{}</td></tr>\n", escape(&v)));
        }
        h.push_str("</table></section>\n");
    }

    /// The architecture table.
    fn architecture_section(&self, h: &mut String) {
        let l = self.table.levels;
        h.push_str(&format!(
            "<section id=\"architecture\"><h2>Architecture {}</h2><p>input {}, conv1 {}, conv2 {}, conv3 {}</p>\n<table>\
             <tr><th>layer</th><th>level</th><th>regions</th><th>input</th><th>filter</th><th>output</th><th>parameters</th><th>names</th></tr>\n",
            self.table.arch, l[0], l[1], l[2], l[3]
        ));
        for r in &self.table.rows {
            h.push_str(&format!(
                "<tr><td>{}</td><td>{}</td><td class=\"n\">{}</td><td>{}</td><td>{}</td><td>{}</td><td class=\"n\">{}</td><td>{}</td></tr>\n",
                escape(&r.layer),
                r.level,
                r.count,
                r.input.map(shape).unwrap_or_else(|| "-".into()),
                r.filter.map(|(a, b)| format!("{a}×{b}")).unwrap_or_else(|| "-".into()),
                shape(r.output),
                r.params,
                escape(&r.regions.join(", "))
            ));
        }
        h.push_str("</table></section>\n");
    }

    /// The evaluation: accuracy and the per-class or per-label table.
    fn evaluation_section(&self, h: &mut String) {
        h.push_str(&format!(
            "<section id=\"metrics\"><h2>Evaluation</h2><p>On <code>{}</code>, split <code>{}</code>.</p>\n",
            escape(&self.data_name),
            escape(&self.split)
        ));
        match self.evaluation {
            Evaluation::Object(e) => {
                h.push_str(&format!(
                    "<p id=\"accuracy\">Recognition: <b>{:.2} %</b> of {} samples; {} draws of {}: mean {:.2} %, variance {:.2}.</p>\n",
                    e.accuracy_percent, e.samples, e.draws.draws, e.draws.size,
                    e.draws.mean_percent, e.draws.variance_percent2
                ));
                h.push_str("<table id=\"per-class\"><tr><th>#</th><th>class</th><th>samples</th><th>error</th></tr>\n");
                for (i, c) in e.per_class.iter().enumerate() {
                    h.push_str(&format!(
                        "<tr><td class=\"n\">{i}</td><td>{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td></tr>\n",
                        escape(&c.label),
                        c.samples,
                        c.error_percent.map_or_else(|| "-".into(), |p| format!("{p:.1} %"))
                    ));
                }
                h.push_str("</table>\n");
            }
            Evaluation::Properties(e) => {
                h.push_str(&format!(
                    "<p id=\"accuracy\">Properties: <b>{:.2} %</b> (mean over the nine outputs at 0.5) of {} samples; {} draws of {}: mean {:.2} %, variance {:.2}.</p>\n",
                    e.accuracy_percent, e.samples, e.draws.draws, e.draws.size,
                    e.draws.mean_percent, e.draws.variance_percent2
                ));
                h.push_str("<table id=\"per-label\"><tr><th>label</th><th>positives</th><th>accuracy</th><th>AUC</th></tr>\n");
                for l in &e.per_label {
                    h.push_str(&format!(
                        "<tr><td>{}</td><td class=\"n\">{}</td><td class=\"n\">{:.2} %</td><td class=\"n\">{}</td></tr>\n",
                        escape(&l.label),
                        l.positives,
                        l.accuracy_percent,
                        l.auc.map_or_else(|| "-".into(), |a| format!("{a:.3}"))
                    ));
                }
                h.push_str("</table>\n");
                h.push_str(&format!(
                    "<p id=\"answers\">Answers as published (one level per property, the largest of its three outputs): all three right for <b>{:.2} %</b> of the samples.</p>\n",
                    e.all_answers_percent
                ));
                h.push_str("<table id=\"per-property\"><tr><th>property</th><th>right</th><th>always the most frequent level</th><th>low answered low / medium / high</th><th>medium</th><th>high</th></tr>\n");
                for a in &e.answers {
                    let row = |r: &[u32; 3]| format!("{} / {} / {}", r[0], r[1], r[2]);
                    h.push_str(&format!(
                        "<tr><td>{}</td><td class=\"n\">{:.2} %</td><td class=\"n\">{:.2} %</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td></tr>\n",
                        escape(&a.property),
                        a.accuracy_percent,
                        a.majority_percent,
                        row(&a.confusion[0]),
                        row(&a.confusion[1]),
                        row(&a.confusion[2])
                    ));
                }
                h.push_str("</table>\n");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escaping() {
        assert_eq!(
            escape("<a href=\"x\">&'"),
            "&lt;a href=&quot;x&quot;&gt;&amp;&#39;"
        );
    }
}
