# Two entry points for a fresh Debian 12 machine (see README.md):
#   make test   installs missing Debian packages, builds (Release) and runs every test
#   make run    installs missing Debian packages, builds and serves http://127.0.0.1:8080
BUILD_DIR ?= build
BUILD_TYPE ?= Release
JOBS ?= $(shell nproc 2>/dev/null || echo 2)
SANITIZE_DIR ?= build-sanitize

# Debian packages the build needs, and those only the tests need (checked with dpkg, installed
# only when missing).
DEB_PACKAGES := build-essential cmake pkg-config libcli11-dev nlohmann-json3-dev zlib1g-dev libeigen3-dev \
                libgtest-dev libgmock-dev libboost-dev libopencv-dev libspdlog-dev libsqlite3-dev cyclonedds-dev cyclonedds-tools
TEST_DEB_PACKAGES := chromium git

# $(call install_missing,PACKAGES)
define install_missing
	@missing=""; for p in $(1); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  echo "installing missing Debian packages:$$missing"; \
	  SUDO=""; [ "$$(id -u)" = 0 ] || SUDO=sudo; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing; \
	fi
endef

.PHONY: all deps e2e-deps configure build run test test-sanitize bench check-parity format clean
HOST ?= 127.0.0.1
PORT ?= 8080

all: build

deps:
	$(call install_missing,$(DEB_PACKAGES))

# The browser test's npm package (playwright-core, pinned by tests/e2e/package-lock.json to a
# release whose engines accept Debian 12's Node.js 18; tests/e2e/.npmrc makes EBADENGINE an error).
# Reinstalled whenever node_modules holds another version than the lock file pins.
# Node.js and npm come from Debian only when the machine has none (a NodeSource nodejs ships its
# own npm, which Debian's npm package would conflict with).
e2e-deps: deps
	$(call install_missing,$(TEST_DEB_PACKAGES))
	@command -v npm >/dev/null || { SUDO=""; [ "$$(id -u)" = 0 ] || SUDO=sudo; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq nodejs npm; }
	@cd tests/e2e && want="$$(sed -n 's/.*"playwright-core": "\(.*\)".*/\1/p' package.json)"; \
	  have="$$(sed -n 's/^  "version": "\(.*\)",$$/\1/p' node_modules/playwright-core/package.json 2>/dev/null)"; \
	  [ -n "$$want" ] && [ "$$want" = "$$have" ] || npm ci --no-audit --no-fund

configure: deps
	cmake -S . -B $(BUILD_DIR) -DCMAKE_BUILD_TYPE=$(BUILD_TYPE)

build: configure
	cmake --build $(BUILD_DIR) -j $(JOBS)

run: build
	./$(BUILD_DIR)/goat serve --host $(HOST) --port $(PORT)

test: build e2e-deps
	cd $(BUILD_DIR) && ctest --output-on-failure -j $(JOBS)
	$(MAKE) --no-print-directory test-sanitize

# Every test again under AddressSanitizer + UndefinedBehaviorSanitizer.
test-sanitize: deps e2e-deps
	cmake -S . -B $(SANITIZE_DIR) -DCMAKE_BUILD_TYPE=Debug -DGOAT_SANITIZE=address,undefined
	cmake --build $(SANITIZE_DIR) -j $(JOBS)
	cd $(SANITIZE_DIR) && ctest --output-on-failure -j $(JOBS)

bench: build
	./$(BUILD_DIR)/goat bench env --layout counter_circuit_o_1order --threads 2

# The external parity check that reviewers run (needs python3 and the shared folder).
check-parity: build
	python3 ../shared/tools/check_simulate.py --goat $(BUILD_DIR)/goat ../shared/data/reference/overcooked

format:
	clang-format -i $$(git ls-files '*.h' '*.cc')

clean:
	rm -rf $(BUILD_DIR) $(SANITIZE_DIR)
