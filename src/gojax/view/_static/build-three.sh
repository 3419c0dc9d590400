#!/usr/bin/env bash
# Rebuild three.gojax.min.js (the 3-D library inlined in gojax's view pages) from the npm registry:
#   bash src/gojax/view/_static/build-three.sh [THREE_VERSION]
# Needs node and npm. Writes three.gojax.min.js and THREE-LICENSE beside this script.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
version="${1:-0.187.0}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
cd "$work"
npm init -y >/dev/null
npm install --no-audit --no-fund --silent "three@$version" esbuild@0.28.2
cp "$here/three-entry.js" entry.js
npx esbuild entry.js --bundle --minify --format=iife --global-name=THREE --target=es2020 \
  --legal-comments=none --banner:js="/* three.js ${version} (https://threejs.org), MIT licence: see THREE-LICENSE. Bundled for gojax by build-three.sh */" \
  --outfile="$here/three.gojax.min.js"
cp node_modules/three/LICENSE "$here/THREE-LICENSE"
