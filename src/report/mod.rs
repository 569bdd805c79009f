//! What a researcher looks at after a run: the HTML report and its pieces.

pub mod html;
