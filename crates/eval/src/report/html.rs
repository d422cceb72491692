//! `index.html`: one page that shows the whole report, with `tables.md`
//! rendered as HTML tables, every figure with its caption, and links to the
//! pages of each measure's mistakes.

use std::fmt::Write;

use pulldown_cmark::{Event, Options, Parser};

/// A figure on the page.
pub struct PageFigure {
    /// File name without extension, relative to the report folder.
    pub stem: String,
    /// Whether an SVG version exists beside the PNG.
    pub has_svg: bool,
    /// What it shows.
    pub caption: String,
}

/// A page of the report besides `index.html`.
pub struct SubPage {
    /// File name, relative to the report folder.
    pub file: String,
    /// What the link says.
    pub title: String,
}

/// Escapes text for HTML content and attribute values.
pub fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The page's style: readable tables, figures at page width.
pub const STYLE: &str = "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}\
figure{margin:2em 0}img{max-width:100%;border:1px solid #ddd}\
table{border-collapse:collapse;margin:1em 0;font-size:0.9em}\
th,td{border:1px solid #ccc;padding:0.25em 0.6em;text-align:right}\
th:first-child,td:first-child{text-align:left}th{background:#eee}\
tr:nth-child(even) td{background:#f8f8f8}code{background:#f2f2f2;padding:0 0.2em}";

/// Markdown as HTML, with tables; raw HTML in the text (a home's name, say)
/// is shown as text, never interpreted.
pub fn markdown_to_html(markdown: &str) -> String {
    let events = Parser::new_ext(markdown, Options::ENABLE_TABLES).map(|event| match event {
        Event::Html(raw) | Event::InlineHtml(raw) => Event::Text(raw),
        other => other,
    });
    let mut out = String::new();
    pulldown_cmark::html::push_html(&mut out, events);
    out
}

/// The head of a page of the report, through the opening of its body.
pub fn head(title: &str) -> String {
    format!(
        "<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{t}</title>\n\
         <style>{STYLE}</style></head><body>\n",
        t = escape(title)
    )
}

/// Renders the page: the tables, the links to the sub-pages, then every
/// figure with its caption.
pub fn page(
    title: &str,
    tables_markdown: &str,
    figures: &[PageFigure],
    pages: &[SubPage],
) -> String {
    let mut out = head(title);
    let _ = write!(
        out,
        "<h1>{t}</h1>\n<p>Files: <a href=\"summary.json\">summary.json</a>, \
         <a href=\"timings.json\">timings.json</a>, <a href=\"pairs.parquet\">pairs.parquet</a>, \
         <a href=\"tables.md\">tables.md</a>.</p>\n",
        t = escape(title)
    );
    if !pages.is_empty() {
        out.push_str("<p>Look at why: ");
        let links: Vec<String> = pages
            .iter()
            .map(|p| format!("<a href=\"{}\">{}</a>", escape(&p.file), escape(&p.title)))
            .collect();
        out.push_str(&links.join(", "));
        out.push_str(".</p>\n");
    }
    out.push_str(&markdown_to_html(tables_markdown));
    for figure in figures {
        let link = if figure.has_svg { "svg" } else { "png" };
        let _ = writeln!(
            out,
            "<figure><a href=\"{s}.{link}\"><img src=\"{s}.png\" alt=\"{c}\"></a><figcaption>{c}</figcaption></figure>",
            s = escape(&figure.stem),
            c = escape(&figure.caption)
        );
    }
    out.push_str("</body></html>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_become_html_tables_and_raw_html_stays_text() {
        let html = markdown_to_html("# T\n\n| a | b |\n|---|---|\n| <script>x</script> | 2 |\n");
        assert!(
            html.contains("<table>") && html.contains("<th>a</th>"),
            "{html}"
        );
        assert!(html.contains("<td>2</td>"), "{html}");
        assert!(!html.contains("<script>"), "{html}");
        assert!(html.contains("&lt;script&gt;"), "{html}");
    }
}
