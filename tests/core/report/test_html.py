"""core.report.html: escaping of text and attributes, the URL of a file name, and the structure of the table,
figure, header and query helpers, each against HTML written out by hand."""
from __future__ import annotations

from html.parser import HTMLParser

import pytest

from semloc.core.report import html as H

VOID = {"meta", "img", "br", "link", "input", "hr"}


class _Tags(HTMLParser):
    """Start/end tags in document order; fails on an end tag that closes anything but the innermost open one."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.stack: list[str] = []
        self.seen: list[tuple[str, dict]] = []
        self.text: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.seen.append((tag, dict(attrs)))
        if tag not in VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        assert self.stack and self.stack[-1] == tag, (tag, self.stack)
        self.stack.pop()

    def handle_data(self, data):
        self.text.append(data)


def parse(fragment: str) -> _Tags:
    p = _Tags()
    p.feed(fragment)
    p.close()
    assert p.stack == [], f"unclosed tags {p.stack}"
    return p


# -- escaping -----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("raw, expected", [
    ("plain", "plain"),
    ("a < b > c", "a &lt; b &gt; c"),
    ("Tom & Jerry", "Tom &amp; Jerry"),
    ('say "hi"', "say &quot;hi&quot;"),
    ("it's", "it&#x27;s"),
    ("<script>alert('x')</script>", "&lt;script&gt;alert(&#x27;x&#x27;)&lt;/script&gt;"),
    ("&amp;", "&amp;amp;"),              # already escaped text is escaped again: it is text, not HTML
    (3.5, "3.5"),
    (None, "None"),
])
def test_esc_escapes_the_five_html_special_characters(raw, expected):
    assert H.esc(raw) == expected


def test_escaped_text_reads_back_as_the_original_in_an_attribute_and_in_text():
    nasty = 'q"1 <b>&\'x\''
    p = parse(f'<p title="{H.esc(nasty)}">{H.esc(nasty)}</p>')
    assert p.seen == [("p", {"title": nasty})]
    assert "".join(p.text) == nasty


# -- file URLs ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("path, expected", [
    ("images/q.png", "images/q.png"),
    ("images/night shot 1.png", "images/night%20shot%201.png"),
    ("db/a#b?.png", "db/a%23b%3F.png"),
    ("x&y.png", "x%26y.png"),
    ("100%.png", "100%25.png"),
    ('a"b.png', "a%22b.png"),
    ("café.png", "caf%C3%A9.png"),        # RFC 3986: UTF-8 bytes, percent-encoded
])
def test_src_percent_encodes_a_relative_file_name_and_keeps_its_slashes(path, expected):
    assert H.src(path) == expected


def test_img_quotes_the_file_name_and_escapes_the_alt_text():
    assert H.img("images/a b.png", 'x"<y>') == '<img src="images/a%20b.png" alt="x&quot;&lt;y&gt;" loading="lazy">'
    assert H.img("c.png", "c", lazy=False) == '<img src="c.png" alt="c">'
    p = parse(H.img("q/night #2?.png", "it's"))
    assert p.seen == [("img", {"src": "q/night%20%232%3F.png", "alt": "it's", "loading": "lazy"})]


# -- tables ---------------------------------------------------------------------------------------------------
def test_table_escapes_head_and_cells():
    got = H.table(["run", "a<b"], [["x&y", 3], ["<i>z</i>", 0.5]])
    assert got == ("<table><tr><th>run</th><th>a&lt;b</th></tr>"
                   "<tr><td>x&amp;y</td><td>3</td></tr>"
                   "<tr><td>&lt;i&gt;z&lt;/i&gt;</td><td>0.5</td></tr></table>")


def test_raw_table_keeps_cell_html_but_still_escapes_the_head():
    got = H.table(["<h>"], [['<a href="r.html">r</a>'], [7]], raw=True)
    assert got == '<table><tr><th>&lt;h&gt;</th></tr><tr><td><a href="r.html">r</a></td></tr><tr><td>7</td></tr></table>'


def test_table_without_rows_is_only_its_head_and_rows_may_be_a_generator():
    assert H.table(["a", "b"], []) == "<table><tr><th>a</th><th>b</th></tr></table>"
    assert H.table(["n"], ([i] for i in range(2))) == "<table><tr><th>n</th></tr><tr><td>0</td></tr><tr><td>1</td></tr></table>"


def test_table_structure_one_row_per_input_row_one_cell_per_value():
    p = parse(H.table(["a", "b", "c"], [[1, 2, 3], [4, 5, 6], [7, 8, 9], [10, 11, 12]]))
    tags = [t for t, _ in p.seen]
    assert tags.count("table") == 1 and tags.count("tr") == 5 and tags.count("th") == 3 and tags.count("td") == 12


# -- figures, swatches ----------------------------------------------------------------------------------------
def test_figure_with_an_image_and_a_class():
    got = H.figure("run 1/q.inliers.png", 'inliers of "q"', "final inliers: <b>3</b>", "mapview")
    assert got == ('<figure class="mapview"><img src="run%201/q.inliers.png" alt="inliers of &quot;q&quot;" loading="lazy">'
                   "<figcaption>final inliers: <b>3</b></figcaption></figure>")


def test_figure_without_a_path_is_only_its_caption():
    assert H.figure(None, "ignored", "no pose: nothing projected") == "<figure><figcaption>no pose: nothing projected</figcaption></figure>"
    assert H.figure(None, "ignored", "c", "true") == '<figure class="true"><figcaption>c</figcaption></figure>'


def test_swatch_is_an_integer_css_rgb_colour():
    assert H.swatch((128, 64, 128)) == '<span class="swatch" style="background: rgb(128, 64, 128)"></span>'
    assert H.swatch((0.9, 255.0, 7)) == '<span class="swatch" style="background: rgb(0, 255, 7)"></span>'


# -- header, page ---------------------------------------------------------------------------------------------
def test_flags_line_escapes_label_and_each_flag():
    assert H.flags_line("run <1>", ["no weights", "a&b"]) == (
        '<p class="flags"><b>run &lt;1&gt;</b> flags: <span class="flag">no weights</span>'
        '<span class="flag">a&amp;b</span></p>')


def test_flags_line_without_flags_says_so():
    got = H.flags_line("semantic", [])
    assert got.startswith('<p class="flags"><b>semantic</b> flags: <span class="noflag">no flags')
    assert 'class="flag"' not in got


def test_header_holds_the_title_and_one_flags_line_per_run_in_order():
    got = H.header("report <x>", [("a", ["f1"]), ("b", [])], note="see index")
    assert got == ('<header class="provenance"><h1>report &lt;x&gt;</h1>'
                   '<p class="flags"><b>a</b> flags: <span class="flag">f1</span></p>'
                   + H.flags_line("b", []) +
                   '<p class="noflag">see index</p></header>')
    assert H.header("t", [("a", ["f"])]) == \
        '<header class="provenance"><h1>t</h1><p class="flags"><b>a</b> flags: <span class="flag">f</span></p></header>'


def test_page_is_a_well_formed_self_contained_document():
    text = H.page("semloc report: <run>", H.header("t", [("r", ["f"])]), H.table(["a"], [["b"]]))
    assert text.startswith("<!DOCTYPE html>\n")
    p = parse(text.removeprefix("<!DOCTYPE html>"))
    tags = [t for t, _ in p.seen]
    assert tags[:4] == ["html", "head", "meta", "title"]
    assert ("meta", {"charset": "utf-8"}) in p.seen
    assert "<title>semloc report: &lt;run&gt;</title>" in text
    assert tags.count("style") == 1 and tags.index("body") > tags.index("style")
    # nothing loaded from outside and no script: the folder opens offline
    assert "script" not in tags and "link" not in tags
    assert "http" not in text and "@import" not in text and "url(" not in text


def test_the_stylesheet_colours_every_query_status():
    for status in ("failed", "wrong", "right", "unknown"):
        assert f".{status} .status {{ background: #" in H.CSS, status


# -- one query's section --------------------------------------------------------------------------------------
def test_query_section_by_hand():
    got = H.query_section("q-a_b", "a<b>.jpg", "night & rain", "wrong", "beyond 0.25 m, 2°", "12 matches",
                          ["<figure>1</figure>", "<figure>2</figure>"], ["<figure>3</figure>"])
    assert got == ('<section class="query wrong" id="q-a_b"><h2>a&lt;b&gt;.jpg <span class="noflag">night &amp; rain</span> '
                   '<span class="status">beyond 0.25 m, 2°</span></h2><p class="facts">12 matches</p>'
                   '<div class="figs"><figure>1</figure><figure>2</figure></div>'
                   '<div class="retrieved"><figure>3</figure></div></section>')


def test_query_section_without_condition_figures_or_retrieved_images():
    got = H.query_section("q-x", "x", None, "failed", "not localized", "", [], [])
    assert got == ('<section class="query failed" id="q-x"><h2>x <span class="status">not localized</span></h2>'
                   '<p class="facts"></p><div class="figs"></div><div class="retrieved"></div></section>')
    p = parse(got)
    assert p.seen[0] == ("section", {"class": "query failed", "id": "q-x"})
