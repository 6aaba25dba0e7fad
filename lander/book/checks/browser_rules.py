"""What the browser check measures on a page and the rules it judges that by.

:data:`INSPECT_PAGE_JS` runs in each page once it has settled (MathJax typeset, images
decoded, every collapsed block opened) and returns its measurements; :func:`judge_layout`
turns them into problems: tables (captioned, their box within the column, a wider table
scrolling with its first column kept in view, readable text, no word split over two lines,
no header row holding only an index name, a data link beside it), figures (a data link
under the caption, or a schematic's statement that it plots none), data links that answer
with a CSV, display equations within the column and not clipped, no object repr, no
parameter cell. :mod:`lander.book.checks.browser_check` drives Chromium and adds the rules about
requests, the console, images and MathJax.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass
class PageReport:
    """What the browser check saw on one page."""

    page: str
    problems: list[str] = field(default_factory=list)
    requests: int = 0
    images: int = 0
    math: int = 0
    tables: int = 0
    split_words: int = 0

    @property
    def ok(self) -> bool:
        """True when the page passed every check."""
        return not self.problems


INSPECT_PAGE_JS = """
(async () => {
  const timeout = (ms) => new Promise((resolve) => setTimeout(() => resolve('timeout'), ms));
  const mathNodes = [...document.querySelectorAll('.math')];
  let mathjax = 'absent';
  if (window.MathJax && window.MathJax.startup && window.MathJax.startup.promise) {
    mathjax = await Promise.race([
      window.MathJax.startup.promise.then(() => 'done', (e) => 'failed: ' + e),
      timeout(%(timeout_ms)d),
    ]);
  } else if (window.MathJax) {
    mathjax = 'not started';
  }
  const images = [...document.images];
  for (const img of images) { img.loading = 'eager'; }
  await Promise.race([
    Promise.all(images.map((img) => img.decode().catch(() => null))),
    timeout(%(timeout_ms)d),
  ]);
  const article = document.querySelector('article.bd-article') || document.querySelector('main')
    || document.body;
  // collapsed blocks (details, toggles) are opened, so that their tables are laid out and
  // measured like the others
  for (const d of article.querySelectorAll('details')) { d.open = true; }
  await new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)));
  const column = article.getBoundingClientRect().width;
  const clean = (s) => (s || '').replace(/\\s+/g, ' ').trim();

  // A word (a run of non-space characters in a cell) is split when its characters lie on
  // more than one line: the client rects of its Range have different vertical positions.
  const lineTops = (range) => {
    const tops = [];
    for (const r of range.getClientRects()) {
      if (r.width <= 0 && r.height <= 0) { continue; }
      const mid = (r.top + r.bottom) / 2;
      if (!tops.some((t) => Math.abs(t.mid - mid) < Math.max(2, 0.5 * r.height))) {
        tops.push({mid: mid});
      }
    }
    return tops.length;
  };
  const splitWordsOf = (cell, limit, examples) => {
    // the cell's text, a line break (<br>) counted as a space
    const nodes = [];
    const walker = document.createTreeWalker(
      cell, NodeFilter.SHOW_TEXT | NodeFilter.SHOW_ELEMENT);
    let text = '';
    for (let n = walker.nextNode(); n; n = walker.nextNode()) {
      if (n.nodeType === Node.ELEMENT_NODE) {
        if (n.tagName === 'BR') { text += ' '; }
        continue;
      }
      nodes.push({node: n, start: text.length});
      text += n.data;
    }
    const at = (offset, end) => {
      for (let i = nodes.length - 1; i >= 0; i--) {
        const s = nodes[i].start;
        if (offset > s || (offset === s && !end) || i === 0) {
          return [nodes[i].node, offset - s];
        }
      }
      return null;
    };
    let count = 0;
    const re = /\\S+/g;
    let m;
    while ((m = re.exec(text)) !== null) {
      const range = document.createRange();
      const a = at(m.index, false);
      const b = at(m.index + m[0].length, true);
      range.setStart(a[0], a[1]);
      range.setEnd(b[0], b[1]);
      if (lineTops(range) > 1) {
        count += 1;
        if (examples.length < limit) {
          // where the word breaks: the characters of each line, joined by ' / '
          const parts = [];
          let line = '';
          let last = null;
          for (let k = 0; k < m[0].length; k++) {
            const r = document.createRange();
            const p = at(m.index + k, false);
            const q = at(m.index + k + 1, true);
            r.setStart(p[0], p[1]);
            r.setEnd(q[0], q[1]);
            const rect = r.getBoundingClientRect();
            const mid = (rect.top + rect.bottom) / 2;
            if (last !== null && Math.abs(mid - last) > Math.max(2, 0.5 * rect.height)) {
              parts.push(line);
              line = '';
            }
            last = mid;
            line += m[0][k];
          }
          parts.push(line);
          examples.push(parts.join(' / '));
        }
      }
    }
    return count;
  };
  // A header row that holds nothing but an index name: text in its first cells only, and
  // every cell after them empty (what pandas writes under the real header row).
  const headerRows = (t) => {
    if (t.tHead) { return [...t.tHead.rows]; }
    const rows = [];
    for (const row of t.rows) {
      if ([...row.cells].every((c) => c.tagName === 'TH')) { rows.push(row); } else { break; }
    }
    return rows;
  };
  const isIndexNameRow = (row) => {
    const texts = [...row.cells].flatMap((c) => Array(c.colSpan || 1).fill(clean(c.innerText)));
    if (texts.length < 2 || texts[texts.length - 1] !== '') { return false; }
    const firstEmpty = texts.indexOf('');
    return firstEmpty > 0 && texts.slice(firstEmpty).every((x) => x === '');
  };
  const dataLinkOf = (el) => {
    const box = el.closest('figure.lander-table-box');
    if (!box) { return null; }
    const link = box.querySelector(':scope > .lander-data a.lander-data-link');
    return link ? link.getAttribute('href') : null;
  };
  const tables = [...article.querySelectorAll('table')].map((t) => {
    const scroll = t.closest('.lander-table-scroll');
    const box = scroll || t;
    const scrolls = !!scroll && scroll.scrollWidth > scroll.clientWidth + 1;
    // the cells of the first column: those that start at the table's left edge
    const left = t.getBoundingClientRect().left;
    const firstCells = [...t.querySelectorAll('th, td')]
      .filter((c) => Math.abs(c.getBoundingClientRect().left - left) < 1.5);
    const examples = [];
    let split = 0;
    let fontPx = Infinity;
    for (const cell of t.querySelectorAll('th, td')) {
      split += splitWordsOf(cell, 5, examples);
      fontPx = Math.min(fontPx, parseFloat(getComputedStyle(cell).fontSize));
    }
    const figure = t.closest('figure, .table-wrapper');
    return {
      width: t.getBoundingClientRect().width,
      box: box.getBoundingClientRect().width,
      scrolls: scrolls,
      stickyFirst: firstCells.length > 0
        && firstCells.every((c) => getComputedStyle(c).position === 'sticky'),
      caption: !!t.querySelector('caption') || !!(figure
        && figure.querySelector('caption, figcaption')),
      head: clean(t.innerText).slice(0, 50),
      navigation: t.classList.contains('lander-navigation'),
      dataLink: dataLinkOf(t),
      indexNameRows: headerRows(t).filter(isIndexNameRow).map((r) => clean(r.innerText)),
      splitWords: split,
      splitExamples: examples,
      fontPx: Number.isFinite(fontPx) ? fontPx : null,
    };
  });
  // Every figure of data has its data link under its caption (in the same cell output);
  // a method schematic says instead that it plots no data.
  const containers = new Map();
  for (const img of article.querySelectorAll('img')) {
    const box = img.closest('.cell_output') || img.closest('figure') || img.parentElement;
    containers.set(box, (containers.get(box) || 0) + 1);
  }
  const figures = [...containers.entries()].map(([box, count]) => ({
    images: count,
    links: box.querySelectorAll('.lander-figure-data a.lander-data-link').length,
    noData: box.querySelectorAll('.lander-figure-data.lander-no-data').length,
    head: clean(box.innerText).slice(0, 60),
  }));
  // Every data link answers with a CSV of a header and at least one row.
  const hrefs = [...new Set([...article.querySelectorAll('a.lander-data-link')]
    .map((a) => a.getAttribute('href')))];
  const dataFiles = await Promise.all(hrefs.map(async (href) => {
    try {
      const response = await fetch(new URL(href, location.href));
      const body = response.ok ? await response.text() : '';
      return {href: href, status: response.status,
              lines: body.split('\\n').filter((l) => l.trim()).length};
    } catch (e) {
      return {href: href, status: 0, lines: 0, error: String(e)};
    }
  }));
  const equations = [...article.querySelectorAll('mjx-container[display="true"]')].map((e) => {
    const holder = e.closest('.math') || e.parentElement;
    return {
      width: e.getBoundingClientRect().width,
      content: e.firstElementChild ? e.firstElementChild.getBoundingClientRect().width : 0,
      clipped: e.scrollWidth > e.clientWidth + 2
        || (holder ? holder.scrollWidth > holder.clientWidth + 2 : false),
    };
  });
  const text = article.innerText || '';
  const reprs = text.match(
    /<[A-Za-z_][\\w.]* object(?: at 0x[0-9a-f]+)?>|<Figure size [^>]*>/g) || [];
  const parameterCells = article.querySelectorAll(
    '.tag_parameters, .tag_injected-parameters').length;
  return {
    url: location.href,
    column: column,
    tables: tables,
    figures: figures,
    dataFiles: dataFiles,
    equations: equations,
    reprs: reprs,
    parameterCells: parameterCells,
    mathjax: mathjax,
    math: mathNodes.length,
    mathRendered: mathNodes.filter((n) => n.querySelector('mjx-container')).length,
    mjxContainers: document.querySelectorAll('mjx-container').length,
    mathErrors: document.querySelectorAll('[data-mjx-error], mjx-merror').length,
    images: images.map((img) => ({src: img.currentSrc || img.src, width: img.naturalWidth})),
  };
})()
"""


#: Pixels a table box or display equation may exceed the article column by (rounding).
WIDTH_SLACK_PX = 2.0
#: The smallest text (px) a table may set its cells in; a table that does not fit the
#: column at this size scrolls inside its own box instead of shrinking further.
MIN_TABLE_FONT_PX = 11.0


def _judge_tables(report: PageReport, inspection: dict[str, Any]) -> None:
    """The table rules: captioned; its box within the column (a wider table scrolls inside
    it, its first column kept in view); text no smaller than :data:`MIN_TABLE_FONT_PX`; no
    word split over two lines in a cell; no header row holding only an index name; a data
    link beside it (tables of class ``lander-navigation``, links between chapters, carry
    none)."""
    column = float(inspection.get("column") or 0.0)
    for table in inspection.get("tables", []):
        head = repr(table["head"])
        box = float(table.get("box", table["width"]))
        if not table["caption"]:
            report.problems.append(f"table without a caption: {head}")
        if column and box > column + WIDTH_SLACK_PX:
            report.problems.append(
                f"table wider than the column ({box:.0f} > {column:.0f} px): {head}"
            )
        if table.get("scrolls") and not table.get("stickyFirst"):
            report.problems.append(f"scrolling table does not keep its first column: {head}")
        font = table.get("fontPx")
        if font is not None and font < MIN_TABLE_FONT_PX:
            report.problems.append(f"table text of {font:g} px (< {MIN_TABLE_FONT_PX:g}): {head}")
        split = int(table.get("splitWords", 0))
        if split:
            shown = ", ".join(repr(w) for w in table.get("splitExamples", []))
            report.problems.append(f"{split} word(s) split over two lines ({shown}): {head}")
        for row in table.get("indexNameRows", []):
            report.problems.append(f"header row with only an index name ({row!r}): {head}")
        if not table.get("navigation") and not table.get("dataLink"):
            report.problems.append(f"table without a data link: {head}")


def _judge_data(report: PageReport, inspection: dict[str, Any]) -> None:
    """Every figure of data with its data link under the caption (a method schematic says
    it plots none), every data link answering with a CSV of a header and a row."""
    for fig in inspection.get("figures", []):
        if fig["links"] + fig["noData"] < fig["images"]:
            report.problems.append(
                f"{fig['images'] - fig['links'] - fig['noData']} figure(s) without a data "
                f"link: {fig['head']!r}"
            )
    for f in inspection.get("dataFiles", []):
        if f["status"] != 200:
            report.problems.append(f"data link answers HTTP {f['status']}: {f['href']}")
        elif f["lines"] < 2:
            report.problems.append(f"data file has no rows: {f['href']}")


def judge_layout(report: PageReport, inspection: dict[str, Any]) -> None:
    """Tables (:func:`_judge_tables`), figures' data (:func:`_judge_data`) and display
    equations within the article column, no object repr printed, no parameter cell
    shown."""
    column = float(inspection.get("column") or 0.0)
    _judge_tables(report, inspection)
    _judge_data(report, inspection)
    for eq in inspection.get("equations", []):
        widest = max(eq["width"], eq["content"])
        if column and widest > column + WIDTH_SLACK_PX:
            report.problems.append(
                f"display equation wider than the column ({widest:.0f} > {column:.0f} px)"
            )
        elif eq.get("clipped"):
            report.problems.append("display equation clipped by its box (it scrolls)")
    for text in inspection.get("reprs", []):
        report.problems.append(f"object repr printed on the page: {text}")
    if inspection.get("parameterCells"):
        report.problems.append(f"{inspection['parameterCells']} parameter cell(s) on the page")
