#!/usr/bin/env bash
# Synthesises the shipped demo speech (exported_models/speech/demo.wav) from its transcript with
# espeak-ng (Debian: apt-get install espeak-ng). The words are chosen for /p b m/ closures and /uw/.
set -euo pipefail
cd "$(dirname "$0")/../exported_models/speech"
espeak-ng -v en-us -s 150 -w demo.wav -f demo.txt
