/* Input/output of programs run on the rlmpc board harness (QEMU mps2-an386, Cortex-M4F).
 *
 * Output and exit go through ARM semihosting (bkpt 0xAB), which QEMU forwards to its
 * standard output and exit status when run with -semihosting-config enable=on,target=native.
 * Doubles and floats are moved out as the hex digits of their IEEE-754 bit pattern, so the
 * host reads back exactly the value computed on the board (rlmpc.export.board.hex_to_double).
 *
 * The harness's start-up code calls main() and exits with its return value: main returning 0
 * is success, any other value is reported by QEMU as the process's exit status.
 */
#ifndef RLMPC_BOARD_IO_H
#define RLMPC_BOARD_IO_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Exit status used when the harness ends a program on a fault or an unexpected interrupt. */
#define BOARD_EXIT_FAULT 125

/* Write a NUL-terminated string to the host's standard output (no newline is added). */
void board_write(const char *s);

/* Write the 16 lower-case hex digits of the bit pattern of x (most significant first). */
void board_write_hex_double(double x);

/* Write the 8 lower-case hex digits of the bit pattern of x (most significant first). */
void board_write_hex_float(float x);

/* Write the 8 lower-case hex digits of v. */
void board_write_hex_u32(uint32_t v);

/* Write v in decimal. */
void board_write_int(long v);

/* End the program with exit status code (0: success); does not return. */
void board_exit(int code) __attribute__((noreturn));

/* Start the tick counter read by board_cycles (SysTick on the core clock). Call it once,
 * before the first board_cycles; without it board_cycles returns a constant. */
void board_cycles_start(void);

/* Core clock ticks since board_cycles_start, from SysTick on the processor clock (25 MHz on
 * mps2-an386), extended to 64 bits by its wrap interrupt. QEMU has no DWT CYCCNT on this
 * board (it reads 0). Under QEMU's -icount shift=N one instruction takes 2^N ns of virtual
 * time, so instructions = ticks * 40 / 2^N: BoardRun.instructions(ticks) on the host does the
 * conversion (run_on_board runs with N = 6 unless told otherwise). This counts executed
 * instructions, not Cortex-M4 cycles. Without -icount the ticks follow host time. */
uint64_t board_cycles(void);

#ifdef __cplusplus
}
#endif

#endif /* RLMPC_BOARD_IO_H */
