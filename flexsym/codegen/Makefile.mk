# Makefile of the generated flexsym torque evaluator (flexsym @FLEXSYM_VERSION@).
#   make            the example and the shared library
#   make run        the example on $(RECORD) (default: the bundled example record)
#   make sanitize   the example built with -fsanitize=address,undefined, run on $(RECORD)
#   make timing     latency of flexsym_torque_eval over $(CALLS) calls (median, 99.9th percentile, max; JSON)
CC ?= cc
CFLAGS ?= -std=c99 -O2 -Wall -Wextra -Werror -pedantic
SANITIZE = -std=c99 -O1 -g -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=all -Wall -Wextra -Werror -pedantic
LDLIBS = -lm
SRC = flexsym_torque.c flexsym_torque_casadi.c
HDR = flexsym_torque.h flexsym_torque_casadi.h
RECORD ?= example_record.csv
CALLS ?= 1000000
MOTION ?= @THETA_I@ @THETA_F@ @T@@MP_EXAMPLE@

all: flexsym_example libflexsym_torque.so

flexsym_example: main.c $(SRC) $(HDR)
	$(CC) $(CFLAGS) -o $@ main.c $(SRC) $(LDLIBS)

libflexsym_torque.so: $(SRC) $(HDR)
	$(CC) $(CFLAGS) -fPIC -shared -o $@ $(SRC) $(LDLIBS)

run: flexsym_example
	./flexsym_example $(RECORD) $(MOTION)

flexsym_example_sanitize: main.c $(SRC) $(HDR)
	$(CC) $(SANITIZE) -o $@ main.c $(SRC) $(LDLIBS)

sanitize: flexsym_example_sanitize
	./flexsym_example_sanitize $(RECORD) $(MOTION) > /dev/null

flexsym_timing: timing.c $(SRC) $(HDR)
	$(CC) $(CFLAGS) -o $@ timing.c $(SRC) $(LDLIBS)

timing: flexsym_timing
	./flexsym_timing $(CALLS)

clean:
	rm -f flexsym_example flexsym_example_sanitize flexsym_timing libflexsym_torque.so

.PHONY: all run sanitize timing clean
