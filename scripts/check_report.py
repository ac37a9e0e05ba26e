"""Render a study's report.html in headless Chromium and check that every figure loaded.

    python scripts/check_report.py out/study/report.html [--chromium /usr/bin/chromium]

Serves the report's folder on localhost, opens a checker page that loads the report in an
iframe, and on the iframe's load counts the images that decoded (``complete``, a natural width).
Prints ``images=N loaded=M`` and exits 1 unless every image loaded. Needs Chromium (Debian:
``apt-get install chromium``); not part of the test suite, which runs without a browser.
"""

from __future__ import annotations

import argparse
import functools
import http.server
import re
import shutil
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

CHECKER = """<!doctype html><html><body><iframe id="r" src="/{name}" width="1200" height="900">
</iframe><pre id="out">pending</pre><script>
document.getElementById('r').addEventListener('load', () => {{
  const doc = document.getElementById('r').contentDocument;
  const imgs = Array.from(doc.images);
  const loaded = imgs.filter(i => i.complete && i.naturalWidth > 0).length;
  document.getElementById('out').textContent = 'images=' + imgs.length + ' loaded=' + loaded
    + ' tables=' + doc.querySelectorAll('table').length;
}});
</script></body></html>"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("report", type=Path)
    ap.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium")
    args = ap.parse_args()
    report = args.report.resolve()
    if not report.is_file():
        print(f"{report} does not exist", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / report.name).write_bytes(report.read_bytes())
        (root / "check.html").write_text(CHECKER.format(name=report.name), encoding="utf-8")
        handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=tmp)
        handler.log_message = lambda *a: None
        server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        threading.Thread(target=server.serve_forever, daemon=True).start()
        url = f"http://127.0.0.1:{server.server_address[1]}/check.html"
        flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", f"--user-data-dir={root / 'profile'}",
                 "--virtual-time-budget=20000", "--dump-dom", url]  # fmt: skip
        dom = subprocess.run([args.chromium, *flags], capture_output=True, text=True, timeout=120)
        server.shutdown()
    m = re.search(r"images=(\d+) loaded=(\d+) tables=(\d+)", dom.stdout)
    if not m:
        print("the checker did not finish:\n" + dom.stdout[-2000:] + dom.stderr[-2000:])
        return 1
    print(m.group(0))
    n, loaded = int(m.group(1)), int(m.group(2))
    return 0 if n > 0 and loaded == n else 1


if __name__ == "__main__":
    sys.exit(main())
