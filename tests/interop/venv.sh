# Sourced by the interop scripts and .ci/run: the one virtual environment
# with python-can, cantools and asammdf (VENV=... to reuse another).
VENV="${VENV:-target/interop-venv}"
if [ ! -x "$VENV/bin/python" ]; then
  python3 -m venv "$VENV"
fi
"$VENV/bin/python" -c "import can, cantools, asammdf, xmlschema, junitparser" 2>/dev/null \
  || "$VENV/bin/pip" install -q --disable-pip-version-check python-can cantools asammdf xmlschema junitparser
export VENV
