"""HTML of the dashboard pages: plain Python strings, every inserted value escaped; one module per
page, and the document around them all (:mod:`app.ui.pages.shell`)."""
