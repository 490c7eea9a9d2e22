# Build the FMI 2.0 C host: `make` (or the equivalent gcc line in README.md).
CC = gcc
CFLAGS = -std=c99 -Wall -Wextra -Wpedantic -O2
LDLIBS = -ldl -lm

# the FMI 2.0 headers: one vendored copy, shared with the FMI guard
FMI2 = ../../src/turbineshell/fmu/guard/fmi2

fmi2_host: fmi2_host.c $(FMI2)/fmi2Functions.h $(FMI2)/fmi2FunctionTypes.h $(FMI2)/fmi2TypesPlatform.h
	$(CC) $(CFLAGS) -I$(FMI2) -o $@ fmi2_host.c $(LDLIBS)

clean:
	rm -f fmi2_host

.PHONY: clean
