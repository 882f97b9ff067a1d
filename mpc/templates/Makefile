# Builds pam_mpc.o (the controller: pam_mpc.c, pam_mpc_ekf.c and pam_mpc_gen.c in one
# relocatable object, for a firmware build), libpam_mpc.so (the same, for tests and tools)
# and example_mpc (closed loop on the exported plant pam_model.c). Honours CC and CFLAGS:
#   make CC=arm-none-eabi-gcc CFLAGS="-O2 -mcpu=cortex-m7" pam_mpc.o
CC ?= cc
LD ?= ld
CFLAGS ?= -O2
ALL_CFLAGS = $(CFLAGS) -std=c99 -fPIC
CTRL = pam_mpc_step.o pam_mpc_ekf.o pam_mpc_gen.o

all: libpam_mpc.so example_mpc pam_mpc.o

pam_mpc_step.o: pam_mpc.c pam_mpc.h pam_mpc_data.h pam_mpc_gen.h
	$(CC) $(ALL_CFLAGS) -c -o $@ pam_mpc.c

pam_mpc_ekf.o: pam_mpc_ekf.c pam_mpc.h pam_mpc_gen.h
	$(CC) $(ALL_CFLAGS) -c -o $@ pam_mpc_ekf.c

pam_mpc_gen.o: pam_mpc_gen.c pam_mpc_gen.h
	$(CC) $(ALL_CFLAGS) -c -o $@ pam_mpc_gen.c

pam_model.o: pam_model.c pam_model.h
	$(CC) $(ALL_CFLAGS) -c -o $@ pam_model.c

pam_mpc.o: $(CTRL)
	$(LD) -r -o $@ $(CTRL)

libpam_mpc.so: $(CTRL)
	$(CC) $(ALL_CFLAGS) -shared -o $@ $(CTRL) -lm

example_mpc: example_mpc.c pam_mpc.h pam_model.h $(CTRL) pam_model.o
	$(CC) $(ALL_CFLAGS) -D_POSIX_C_SOURCE=199309L -o $@ example_mpc.c $(CTRL) pam_model.o -lm

clean:
	rm -f libpam_mpc.so example_mpc *.o

.PHONY: all clean
