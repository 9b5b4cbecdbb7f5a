"""The images a replay report's ``index.html`` shows (shared by the report tests)."""

from html.parser import HTMLParser
from pathlib import Path

PNG_MAGIC = b'\x89PNG\r\n\x1a\n'


class _Images(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.images: list[str] = []

    def handle_starttag(self, tag, attrs):
        if tag == 'img':
            self.images.append(dict(attrs)['src'])


def image_sources(report: Path) -> list[str]:
    """``src`` of every ``<img>`` in ``report/index.html``, in page order."""
    parser = _Images()
    parser.feed((report / 'index.html').read_text())
    return parser.images
