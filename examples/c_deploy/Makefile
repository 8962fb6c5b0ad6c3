# make: export the README loop and build and run the C program that drives it.
PYTHON ?= python
CC ?= cc

trajectory.txt: loop
	./loop > $@

loop: main.c build/loop.o
	$(CC) -O2 -Wall -Ibuild main.c build/loop.o -lm -o $@

build/loop.o build/loop.h: readme_loop.py
	$(PYTHON) readme_loop.py build

clean:
	rm -rf build loop trajectory.txt

.PHONY: clean

# make udp: the second example, a controller in C against the rig served over UDP (udp_plant.py)
udp:
	$(PYTHON) udp_plant.py

.PHONY: udp

# make palpation: the paper's palpation controller exported and run from C against the rig (palpation_controller.py)
palpation:
	$(PYTHON) palpation_controller.py

.PHONY: palpation
