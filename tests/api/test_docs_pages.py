"""``/docs`` and ``/redoc`` load everything from the service itself (they work offline), and
their policy lets them load nothing else."""

from __future__ import annotations

import base64
import hashlib
import re
from html.parser import HTMLParser
from pathlib import Path

import pytest
from fastapi import FastAPI

from app.api import docs_pages


class _Page(HTMLParser):
    """The URLs a page loads (``src``, ``href``, ``spec-url``) and the text of its inline scripts."""

    def __init__(self) -> None:
        super().__init__()
        self.urls: list[str] = []
        self.inline: list[str] = []
        self._in_inline = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        found = {k: v for k, v in attrs if k in ("src", "href", "spec-url") and v}
        self.urls.extend(found.values())
        self._in_inline = tag == "script" and "src" not in found
        if self._in_inline:
            self.inline.append("")

    def handle_endtag(self, tag: str) -> None:
        if tag == "script":
            self._in_inline = False

    def handle_data(self, data: str) -> None:
        if self._in_inline:
            self.inline[-1] += data


@pytest.mark.parametrize(("path", "assets"), [
    ("/docs", {docs_pages.SWAGGER_JS, docs_pages.SWAGGER_CSS, docs_pages.FAVICON}),
    ("/redoc", {docs_pages.REDOC_JS, docs_pages.FAVICON, "/openapi.json"}),
])
def test_the_api_docs_load_only_the_service_s_own_files_and_each_answers(client, path, assets):
    page = client.get(path)
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert "http://" not in page.text and "https://" not in page.text and "//cdn" not in page.text
    parsed = _Page()
    parsed.feed(page.text)
    scripted = [u for text in parsed.inline for u in re.findall(r"url: '([^']+)'", text)]  # Swagger UI's spec
    urls = set(parsed.urls) | set(scripted)
    assert assets <= urls
    assert all(u.startswith("/") and not u.startswith("//") for u in urls), urls
    for url in urls:
        r = client.get(url)
        assert r.status_code == 200, url
        assert r.headers["content-type"].split(";")[0] in {
            "text/javascript", "application/javascript", "text/css", "image/svg+xml", "application/json"}, url


def test_the_api_docs_pages_allow_their_own_inline_script_by_hash_and_nothing_from_elsewhere(client):
    for path in ("/docs", "/redoc"):
        page = client.get(path)
        policy = dict(d.strip().split(" ", 1) for d in page.headers["content-security-policy"].split(";"))
        parsed = _Page()
        parsed.feed(page.text)
        hashes = {f"'sha256-{base64.b64encode(hashlib.sha256(s.encode()).digest()).decode()}'" for s in parsed.inline}
        assert set(policy["script-src"].split()) == {"'self'", *hashes}
        assert policy["default-src"] == "'none'" and policy["frame-ancestors"] == "'none'"
        assert policy["img-src"] == "'self' data:" and policy["connect-src"] == "'self'"
        assert page.headers["x-content-type-options"] == "nosniff"
    assert len(_inline_scripts(client, "/docs")) == 1 and _inline_scripts(client, "/redoc") == []


def _inline_scripts(client, path: str) -> list[str]:
    parsed = _Page()
    parsed.feed(client.get(path).text)
    return parsed.inline


def test_the_vendored_files_keep_their_licences():
    vendor = Path(docs_pages.__file__).resolve().parents[1] / "static" / "vendor"
    for name in ("swagger-ui/LICENSE", "swagger-ui/NOTICE", "swagger-ui/swagger-ui-bundle.js.LICENSE.txt",
                 "redoc/LICENSE", "redoc/redoc.standalone.js.LICENSE.txt"):
        assert (vendor / name).stat().st_size > 0, name


def test_docs_need_an_openapi_document():
    with pytest.raises(ValueError, match="OpenAPI"):
        docs_pages.install_docs(FastAPI(openapi_url=None, docs_url=None, redoc_url=None))
