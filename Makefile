# Two commands do all set-up on a fresh clone: `make run` and `make test`.
VENV   ?= .venv
PYTHON ?= python3
PY     := $(VENV)/bin/python
AMB    := $(VENV)/bin/amb
STAMP  := $(VENV)/.installed
RECIPE ?= recipes/ambs.yaml
OUT    ?= artefacts

.PHONY: install run test test-slow test-costs bench bench-chain clean plant verify variant config2 rotor-b own-fe zoo-001 zoo-000 examples zoo deploy ci-plants

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

run: $(STAMP)
	$(AMB) run $(RECIPE) --out $(OUT); rc=$$?; $(AMB) report $(OUT) && exit $$rc

plant: $(STAMP)
	$(AMB) plant $(RECIPE) --out $(OUT)

verify: $(STAMP)
	$(AMB) verify $(RECIPE) --out $(OUT)

test: $(STAMP)
	OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 $(PY) -m pytest -q -n 2 -m "not slow"

test-slow: $(STAMP)
	OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 $(PY) -m pytest -q -n 2 -m slow

# `make test` measured: CPU seconds (with the forked workers and subprocesses) and wall seconds per test module,
# written to tests/costs.json, which orders the modules of `make test` (dearest first within each need level)
test-costs: $(STAMP)
	OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 $(PY) -m pytest -q -n 2 -m "not slow" --cost-report tests/costs.json

variant: $(STAMP)
	$(AMB) run recipes/ambs_variant.yaml --out $(OUT)/variant

config2: $(STAMP)
	$(AMB) run recipes/ambs_config2.yaml --out $(OUT)/config2

rotor-b: $(STAMP)
	$(AMB) run recipes/own_spindle_file.yaml --out $(OUT)/rotor_b

own-fe: $(STAMP)
	$(AMB) run recipes/own_spindle_fe.yaml --out $(OUT)/own_fe

# a zoo spindle the defaults were not tuned on (ambdesign.zoo, seed 0 index 1), commissioned; CI runs it
zoo-001: $(STAMP)
	$(AMB) run recipes/zoo_s0_001.yaml --out $(OUT)/zoo_s0_001

# the stiff high-speed zoo spindle with a collocated bending mode (seed 0 index 0: first bending 1269 Hz, top speed
# 755 Hz), commissioned; proposed as CI's second zoo spindle (.ci/run)
zoo-000: $(STAMP)
	$(AMB) run recipes/zoo_s0_000.yaml --out $(OUT)/zoo_s0_000

# CI's other shipped plants (.ci/run), each run end to end and its metrics compared with its stored table
# (tests/metric_tables/: a refactoring changes no result).  `make -k -j2 --output-sync=target ci-plants` runs two chains
# at a time, each on one worker process and one thread (AMB_WORKERS=1 AMB_THREADS=1): a chain alone keeps 1.7 of
# the two cores busy (its serial parts leave one idle), two single-worker chains keep both; the results do not
# depend on the workers (tests/test_verify_parallel.py, tests/test_stabilise_search.py), and the tables check it.
# Listed the longest first, so that the last chain started is a short one
CI_PLANTS := ambs_variant own_spindle_fe zoo_s0_000 zoo_s0_001 ambs_config2 own_spindle_file
# a static pattern rule, so that the targets can be phony (make skips the implicit-rule search, pattern rules
# included, for a phony target: a phony ci-plant-% did nothing)
CI_PLANT_TARGETS := $(addprefix ci-plant-,$(CI_PLANTS))
.PHONY: $(CI_PLANT_TARGETS)
ci-plants: $(CI_PLANT_TARGETS)

$(CI_PLANT_TARGETS): ci-plant-%: $(STAMP)
	@t0=$$(date +%s); AMB_WORKERS=1 AMB_THREADS=1 $(AMB) run recipes/$*.yaml --out $(OUT)/ci/$* \
	  && $(PY) tools/metric_table.py check $(OUT)/ci/$* tests/metric_tables/$*.json; rc=$$?; \
	  echo "ci: $* $$(( $$(date +%s) - t0 )) s, exit $$rc"; exit $$rc

examples: $(STAMP)
	$(PY) recipes/examples/make_examples.py

# the bank's notches come from detect.h5; --recipe only checks that OUT was made from RECIPE (exit 2 otherwise)
deploy: $(STAMP)
	$(AMB) deploy $(OUT) --out $(OUT)/deploy --recipe $(RECIPE)
	$(MAKE) -C $(OUT)/deploy test

zoo: $(STAMP)
	$(PY) benchmarks/zoo.py --n $(or $(N),24) --seed $(or $(SEED),0) --json $(OUT)/zoo/zoo_s$(or $(SEED),0).json --out $(OUT)/zoo

bench: $(STAMP)
	$(PY) benchmarks/bench_sim.py

# wall and CPU time per stage (default recipe and a zoo spindle), simulator rates, old vs new
# kernels; BASE=<commit> also times the chains on that commit in the same run
bench-chain: $(STAMP)
	$(PY) benchmarks/bench_chain.py $(if $(BASE),--baseline-rev $(BASE)) --json $(OUT)/bench_chain.json

clean:
	rm -rf $(OUT)/*.h5 $(OUT)/*.json $(OUT)/figures
