# Build the example program of the generated C package @PACKAGE@ (see README.md).
#
# make predefines CC=cc, so `CC ?= gcc` alone would never apply: the origin test
# replaces only that built-in default; `make CC=clang` or CC in the environment win.
ifeq ($(origin CC),default)
CC = gcc
endif
CC ?= gcc
CFLAGS ?= -std=c99 -O2 -Wall -Wextra -Werror -Wno-unused-parameter
@SOLVER_FLAGS@LDLIBS += -lm

example: main.c @PACKAGE@.c @PACKAGE@.h
	$(CC) $(CFLAGS) $(CPPFLAGS) -o $@ main.c @PACKAGE@.c $(LDFLAGS) $(LDLIBS)

run: example
	./example @EXAMPLE_ARGS@

clean:
	rm -f example

.PHONY: run clean
