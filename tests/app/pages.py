"""What the status-page tests share: the page parsed with html.parser (nesting, tags, links, text) and the check that
every link opens a file."""

from __future__ import annotations

import os
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote_to_bytes

VOID = {"meta", "br", "hr", "img", "input", "link"}
TAGS = {
    "html",
    "head",
    "meta",
    "title",
    "style",
    "body",
    "h1",
    "h2",
    "p",
    "span",
    "code",
    "table",
    "tr",
    "th",
    "td",
    "a",
}


class Page(HTMLParser):
    """One status page: its tags, links, text; ``errors`` says where it is not well formed."""

    def __init__(self, text: str) -> None:
        super().__init__(convert_charrefs=True)
        self.stack: list[str] = []
        self.tags: list[str] = []
        self.links: list[str] = []
        self.meta: list[dict[str, str | None]] = []
        self.errors: list[str] = []
        self.chunks: list[str] = []
        self.ids: dict[str, str] = {}  # id -> the text inside the element
        self._open_ids: list[tuple[str, int, int]] = []  # id, depth, chunk index
        self.feed(text)
        self.close()
        if self.stack:
            self.errors.append(f"unclosed {self.stack}")

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append(tag)
        a = dict(attrs)
        if tag == "meta":
            self.meta.append(a)
        if tag == "a":
            self.links.append(a.get("href") or "")
        if tag not in VOID:
            self.stack.append(tag)
            if a.get("id"):
                self._open_ids.append((str(a["id"]), len(self.stack), len(self.chunks)))

    def handle_endtag(self, tag: str) -> None:
        if tag in VOID:
            return
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"</{tag}> closes {self.stack[-1:]}")
            return
        if self._open_ids and self._open_ids[-1][1] == len(self.stack):
            name, _depth, start = self._open_ids.pop()
            self.ids[name] = "".join(self.chunks[start:])
        self.stack.pop()

    def handle_data(self, data: str) -> None:
        if self.stack[-1:] != ["style"]:
            self.chunks.append(data)

    @property
    def text(self) -> str:
        return "".join(self.chunks)


def read(outbox: Path) -> Page:
    """OUTBOX/index.html parsed, checked well formed, with the page's fixed parts: a refresh, no script."""
    raw = (outbox / "index.html").read_bytes()
    page = Page(raw.decode("utf-8"))  # valid UTF-8 whatever the names were
    assert page.errors == [], page.errors
    assert set(page.tags) <= TAGS, set(page.tags) - TAGS  # no script, no image, nothing a name smuggled in
    refresh = [m for m in page.meta if (m.get("http-equiv") or "").lower() == "refresh"]
    assert len(refresh) == 1 and int(str(refresh[0]["content"])) > 0
    return page


def target(outbox: Path, link: str) -> bytes:
    """Where a relative link of the page leads, as a file-system path (bytes: a name need not be UTF-8)."""
    assert link and "://" not in link and not link.startswith("/"), link
    return os.path.normpath(os.path.join(os.fsencode(outbox), unquote_to_bytes(link)))


def dead_links(outbox: Path, page: Page) -> list[str]:
    return [link for link in page.links if not os.path.isfile(target(outbox, link))]
