# Build the FMI 2.0 C host: `make` (or the equivalent gcc line in README.md).
CC = gcc
CFLAGS = -std=c99 -Wall -Wextra -Wpedantic -O2
LDLIBS = -ldl -lm

fmi2_host: fmi2_host.c include/fmi2Functions.h include/fmi2FunctionTypes.h include/fmi2TypesPlatform.h
	$(CC) $(CFLAGS) -Iinclude -o $@ fmi2_host.c $(LDLIBS)

clean:
	rm -f fmi2_host

.PHONY: clean
