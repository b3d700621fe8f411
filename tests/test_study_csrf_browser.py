"""Cross-site request forgery from a second origin, in a real headless browser: a page served on
another loopback port, opened in the Chromium where the experimenter is logged in, posts an
auto-submitting form and a no-cors fetch to the withdraw endpoint; the participant survives.
The experimenter page's own withdraw button (same origin, CSRF token) still deletes, and its
logout ends the session. Playwright drives Debian's ``chromium`` (never a downloaded browser).
"""

from __future__ import annotations

import http.server
import os
import shutil
import threading
from pathlib import Path

import httpx
from playwright.sync_api import sync_playwright

from _study_server import free_port, start_server
from choiceset.study._simulate import act_as_page

STUDY = Path(__file__).parent / "study_quick.toml"
CHROMIUM = os.environ.get("CHOICESET_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run"]

ATTACK = """<!doctype html><html><body>
<form id="f" method="POST" action="{target}" enctype="text/plain">
<input name='{{"a":"' value='"}}'></form>
<script>
fetch("{target}", {{method: "POST", mode: "no-cors", credentials: "include",
  headers: {{"Content-Type": "text/plain"}}, body: "{{}}"}})
  .finally(() => {{ document.title = "fetched"; document.getElementById("f").submit(); }});
</script></body></html>"""


def _serve_attack(html: str) -> tuple[http.server.HTTPServer, str]:
    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            body = html.encode()
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args: object) -> None:
            pass

    port = free_port()
    srv = http.server.HTTPServer(("127.0.0.1", port), Handler)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    return srv, f"http://127.0.0.1:{port}/attack.html"


def test_a_second_origin_cannot_withdraw_a_participant(tmp_path):
    assert Path(CHROMIUM).is_file(), f"no chromium at {CHROMIUM} (apt-get install -y chromium)"
    server = start_server(STUDY, tmp_path / "study.sqlite")
    auth = {"Authorization": f"Bearer {server.token}"}
    attack = None
    try:
        with httpx.Client(base_url=server.url, timeout=60) as participant:
            act_as_page(participant)
            r = participant.post("/api/consent", json={"agree": True})
            assert r.status_code == 200, r.text
            pid = r.json()["participant"]
        target = f"{server.url}/api/experimenter/participants/{pid}/withdraw"
        attack, attack_url = _serve_attack(ATTACK.format(target=target))
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            ctx = browser.new_context()
            ctx.set_default_timeout(15000)
            page = ctx.new_page()
            page.goto(server.login_url)  # the experimenter logs in: the session cookie
            page.wait_for_selector(f"a[data-pid={pid}]")
            cookie = {c["name"]: c for c in ctx.cookies()}["cs_experimenter"]
            assert cookie["httpOnly"] and cookie["sameSite"] == "Strict"
            assert cookie["value"] != server.token and cookie["expires"] > 0
            # the forged requests, from the other port (same site: the cookie goes with them)
            evil = ctx.new_page()
            with evil.expect_navigation(url=target):
                evil.goto(attack_url)
            assert "403" in evil.content() or "cross-origin" in evil.content()
            alive = httpx.get(f"{server.url}/api/experimenter/participants/{pid}", headers=auth)
            assert alive.status_code == 200  # not deleted
            # the experimenter page's own button still withdraws (its CSRF token)
            page.on("dialog", lambda d: d.accept())
            page.click(f"a[data-pid={pid}]")
            page.click("#withdraw")
            page.wait_for_selector("text=withdrawn")
            gone = httpx.get(f"{server.url}/api/experimenter/participants/{pid}", headers=auth)
            assert gone.status_code == 404
            page.click("#logout")
            page.wait_for_selector("text=Experimenter login required")
            browser.close()
    finally:
        if attack is not None:
            attack.shutdown()
        server.stop()
