"""What the browser tests share: Debian's chromium and the arguments Playwright starts it
with (headless, no GPU, nothing fetched from the network)."""

from pathlib import Path

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
