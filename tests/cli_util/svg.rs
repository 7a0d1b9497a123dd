//! The `<text>` elements of an SVG drawn by plotters, for the tests that
//! read a figure's words back.

/// A `<text>` element: position, anchor, size, rotation and content.
#[derive(Debug, Clone)]
pub struct Text {
    pub x: f64,
    pub y: f64,
    pub anchor: String,
    pub size: f64,
    pub rotated: bool,
    pub content: String,
}

pub fn texts(svg: &str) -> Vec<Text> {
    let attr = |tag: &str, name: &str| -> Option<String> {
        let i = tag.find(&format!(" {name}=\""))? + name.len() + 3;
        tag[i..].split('"').next().map(str::to_string)
    };
    let mut out = Vec::new();
    let mut rest = svg;
    while let Some(i) = rest.find("<text") {
        let after = &rest[i..];
        let open_end = after.find('>').unwrap();
        let close = after.find("</text>").unwrap();
        let tag = &after[..open_end];
        let num = |n: &str| attr(tag, n).and_then(|v| v.parse().ok()).unwrap_or(f64::NAN);
        out.push(Text {
            x: num("x"),
            y: num("y"),
            anchor: attr(tag, "text-anchor").unwrap_or_default(),
            size: num("font-size"),
            rotated: attr(tag, "transform").is_some(),
            content: after[open_end + 1..close].trim().replace("&amp;", "&").replace("&lt;", "<").replace("&gt;", ">"),
        });
        rest = &after[close..];
    }
    out
}
