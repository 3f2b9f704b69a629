# Two commands set everything up on a fresh machine: `make demo` and `make test`.
# Both create .venv/ (Python 3.11, pinned requirements) on first use.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python

.PHONY: demo test test-fast test-core test-blender test-releases povray extension clean

$(VENV)/.installed: requirements.txt
	$(PYTHON) -c 'import sys; assert sys.version_info[:2] == (3, 11), "Python 3.11 is needed for bpy 5.0.1, found " + sys.version' 
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	touch $@

# The main job on the embedded demo creature: out/demo.blend (the collage, playing) and out/demo.png.
demo: $(VENV)/.installed
	$(PY) -m animcollage bake demo -k auto -o out/demo.blend --render out/demo.png --frame 12

# `make test`: the whole suite on the pinned Blender (bpy 5.0.1), and on every other supported
# release (RELEASES) the bad-input cases and the extension's install with Run All (on 5.2 also the
# core without its slow tests: CORE_RELEASES), two jobs at a time. `make test-core`: the Blender-free
# core only (tests/core); `make test-blender`: the Blender layer (tests/blender, the extension linked
# into bpy). The pinned suite is those two, run as two processes so that both cores stay busy.
# Packing: test-core starts at once, beside the extension's build (`make extension`: the zips every
# Blender installs, built once); every other job waits for that build (AFTER_EXTENSION), so that the
# jobs then start in the order of TEST_JOBS as a core frees (make would otherwise start the jobs that
# need no zip first, and the longest, the pinned Blender layer, last): the two long ones, then the
# short ones in turn, so that both cores end about together. `make test-fast`: the core without the
# tests marked slow (pyproject.toml has the markers), for the edit-test loop.
TEST_JOBS := test-blender test-core test-bpy-4.2 test-core-5.2 test-bpy-4.5 test-bpy-5.2
test:
	$(MAKE) --no-print-directory -j2 -Otarget AFTER_EXTENSION=extension $(TEST_JOBS)

test-fast: $(VENV)/.installed
	$(PY) -m pytest -q -m "not slow" tests/core

test-core: $(VENV)/.installed
	$(PY) -m pytest -q tests/core

test-blender: $(VENV)/.installed povray extension
	ANIMCOLLAGE_DIST=$(DIST) $(PY) -m pytest -q tests/blender

# The other supported Blenders, each its bpy release from PyPI in a venv of its own, .venv-bpy-<release>
# (made once, reused): the pinned requirements with that bpy, and the numpy the Blender ships.
RELEASES := 4.2 4.5 5.2
BPY_4.2 := bpy==4.2.23 numpy==1.26.4
BPY_4.5 := bpy==4.5.17 numpy==1.26.4
BPY_5.2 := bpy==5.2.3
PYTHON_4.2 := $(PYTHON)
PYTHON_4.5 := $(PYTHON)
PYTHON_5.2 = $(shell pyenv prefix 3.13.0 2>/dev/null || echo /python-3.13-not-found)/bin/python3.13
# Bad input, the extension installed from its zip (Run All leaving a scene ready for F12, its registered
# command's bake, a new k, Esc, an upright import), a baked .blend opened again by the Blender that wrote it, a
# sheet part on Surface Deform, the binds' fallbacks and Run All on an artist's first rig. The zips' contents
# are checked once, by the pinned run (they are the same files whichever Blender reads them).
BLENDER_RELEASE_TESTS := tests/blender/test_extension.py \
  --deselect tests/blender/test_extension.py::test_one_validated_zip_per_platform_with_only_the_addon \
  --deselect tests/blender/test_extension.py::test_bundled_wheels_are_the_pins_and_cover_their_dependencies \
  tests/blender/test_bake.py::test_bake_errors \
  tests/blender/test_bind.py::test_surface_deform_on_a_cell_with_a_degenerate_triangle_binds_without_it \
  tests/blender/test_rigs.py \
  tests/blender/test_batch.py::test_unknown_option_is_one_error \
  tests/blender/test_bake.py::test_bake_writes_a_playing_collage \
  tests/blender/test_bake.py::test_a_sheet_part_rides_its_cell_by_surface_deform
# The core on the releases whose Python or numpy differ from the pinned run's: 5.2 (Python 3.13, numpy 2),
# every module's tests but not those marked slow (whole pipelines on real sequences, which the pinned run
# has run on the same functions). 4.2 and 4.5 have the pinned run's Python, numpy and other packages, so
# there it would only repeat that run.
CORE_RELEASES := 5.2

.venv-bpy-%/.installed: requirements.txt
	rm -rf .venv-bpy-$*
	$(PYTHON_$*) -m venv .venv-bpy-$*
	.venv-bpy-$*/bin/python -m pip install --quiet --upgrade pip
	grep -v -i -E '^(bpy|numpy)==' requirements.txt > .venv-bpy-$*/requirements.txt
	.venv-bpy-$*/bin/python -m pip install --quiet $(BPY_$*) -r .venv-bpy-$*/requirements.txt
	touch $@

test-releases: $(RELEASES:%=test-bpy-%) $(CORE_RELEASES:%=test-core-%)

.PRECIOUS: .venv-bpy-%/.installed

test-bpy-%: .venv-bpy-%/.installed extension
	@echo "Blender $* (bpy from .venv-bpy-$*):"
	ANIMCOLLAGE_DIST=$(DIST) .venv-bpy-$*/bin/python -m pytest -q $(BLENDER_RELEASE_TESTS)

test-core-%: .venv-bpy-%/.installed $(AFTER_EXTENSION)
	@echo "The core with Blender $*'s Python and packages (.venv-bpy-$*), without the slow tests:"
	.venv-bpy-$*/bin/python -m pytest -q -m "not slow" tests/core

# Debian's POV-Ray, which the POV-Ray export tests render with (installed as root when missing).
povray:
	@command -v povray >/dev/null || { apt-get update -q && apt-get install -y -q povray >/dev/null; } \
	  || { echo "POV-Ray is needed for the tests: apt-get install povray (as root)"; exit 1; }

# `make extension`: one dist/animcollage-<version>-<platform>.zip per platform of blender_manifest.toml
# (DIST=folder to put them elsewhere), built and validated by Blender's own extension tool (bpy ships it).
# The zips bundle the wheels the manifest lists (unmodified PyPI files; the manifest is the one list),
# downloaded into wheels/ (numpy is left out: Blender has its own). Each zip holds the wheels for both
# Pythons of WHEEL_PYTHONS side by side, so it installs in every Blender from 4.2 on: Blender's
# installer unpacks only the wheels of its own Python and platform.
BLENDER_EXT := $(VENV)/lib/python3.11/site-packages/bpy/5.0/scripts/addons_core/bl_pkg/cli/blender_ext.py
WHEEL_PLATFORMS := manylinux_2_28_x86_64 win_amd64 macosx_12_0_arm64
# Blender's Pythons: 3.11 (Blender 4.2 to 5.0) and 3.13 (Blender 5.2).
WHEEL_PYTHONS := 3.11 3.13
DIST ?= dist
# dist==version of every wheel the manifest lists (tests/blender/test_extension.py checks them against requirements.txt).
WHEEL_PINS = $(shell sed -n 's|^ *"\./wheels/\([^-]*\)-\([^-]*\)-.*|\1==\2|p' blender_manifest.toml | sort -u)

wheels/.downloaded: blender_manifest.toml $(VENV)/.installed
	for python in $(WHEEL_PYTHONS); do for platform in $(WHEEL_PLATFORMS); do \
	  $(PY) -m pip download --quiet --only-binary=:all: --no-deps --python-version $$python \
	    --platform $$platform --dest wheels $(WHEEL_PINS) || exit 1; \
	done; done
	touch $@

extension: $(VENV)/.installed wheels/.downloaded
	mkdir -p $(DIST) && rm -f $(DIST)/animcollage-*.zip
	$(PY) $(BLENDER_EXT) build --source-dir . --output-dir $(DIST) --split-platforms
	for zip in $(DIST)/animcollage-*.zip; do $(PY) $(BLENDER_EXT) validate $$zip || exit 1; done

clean:
	rm -rf out dist
