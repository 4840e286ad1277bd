//! The page, embedded in the binary: it works offline and fetches nothing from elsewhere.

/// The page; `{{TOKEN}}` is replaced by the session token when served.
pub(crate) const INDEX_HTML: &str = include_str!("../assets/index.html");
/// Its script.
pub(crate) const APP_JS: &str = include_str!("../assets/app.js");
/// Its style.
pub(crate) const STYLE_CSS: &str = include_str!("../assets/style.css");
