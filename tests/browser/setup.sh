#!/usr/bin/env bash
# Installs what the browser tests need: Debian's Chromium, Firefox ESR and Xvfb (when missing), and
# playwright-core (Chromium) and puppeteer-core (Firefox, over WebDriver BiDi) from
# package-lock.json. Playwright's own browser downloads cannot work here (no internet at test
# time), so the tests drive the system browsers.
set -euo pipefail
cd "$(dirname "$0")"
missing=""
[ -x /usr/bin/chromium ] || missing="$missing chromium"
[ -x /usr/bin/firefox-esr ] || [ -x /usr/bin/firefox ] || missing="$missing firefox-esr"
# Headless Firefox offers no WebGL without a GPU; headed under Xvfb it renders with Mesa's llvmpipe.
[ -x /usr/bin/Xvfb ] || missing="$missing xvfb"
if [ -n "$missing" ]; then
  echo "setup: installing Debian's$missing"
  sudo_=""
  [ "$(id -u)" -ne 0 ] && sudo_="sudo"
  $sudo_ apt-get update -qq
  # shellcheck disable=SC2086 # one word per package
  DEBIAN_FRONTEND=noninteractive $sudo_ apt-get install -y -qq $missing >/dev/null
fi
if [ ! -d node_modules/playwright-core ] || [ ! -d node_modules/puppeteer-core ]; then
  echo "setup: npm ci (playwright-core; puppeteer-core drives Firefox when it is installed)"
  npm ci --no-audit --no-fund --loglevel=error || npm install --no-audit --no-fund --loglevel=error
fi
