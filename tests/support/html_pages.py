"""What a self-contained HTML report must be: it parses, holds every figure inline (SVG,
or an image from a data URI), and loads nothing from anywhere (no src or href that leaves
the file, no script)."""
from html.parser import HTMLParser


class _Page(HTMLParser):
    def __init__(self):
        super().__init__()
        self.svg = self.images = 0
        self.external, self.scripts, self.open = [], 0, []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        self.svg += tag == "svg" and "svg" not in self.open
        self.images += tag == "img" and str(attrs.get("src", "")).startswith("data:image/")
        self.scripts += tag == "script"
        for key, value in attrs.items():
            if key.split(":")[-1] not in ("src", "href") or value is None:
                continue
            if value.startswith(("http:", "https:", "//", "file:")) or (
                    key == "src" and not value.startswith("data:")):
                self.external.append(f"<{tag} {key}={value!r}>")
        if tag in ("svg", "figure"):
            self.open.append(tag)

    def handle_endtag(self, tag):
        if tag in ("svg", "figure") and tag in self.open:
            self.open.remove(tag)


def check_self_contained(path):
    """Parse the HTML file ``path``; returns the number of inline figures (SVG and data-URI
    images).  AssertionError if anything would load from outside the file."""
    page = _Page()
    page.feed(path.read_text())
    page.close()
    assert not page.external and not page.scripts, (page.external, page.scripts)
    return page.svg + page.images
