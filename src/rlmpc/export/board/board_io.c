/* Semihosting output and exit, hex output of floating-point bit patterns, a SysTick-based
 * cycle counter, and the newlib system calls a program may pull in (_write, _sbrk) for the
 * rlmpc board harness. See board_io.h. */
#include <errno.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "board_io.h"

/* ARM semihosting operation numbers and exit reasons. */
#define SYS_WRITE0 0x04
#define SYS_EXIT 0x18
#define SYS_EXIT_EXTENDED 0x20
#define ADP_Stopped_ApplicationExit 0x20026
#define ADP_Stopped_RunTimeErrorUnknown 0x20023

static uint32_t semihost(uint32_t op, const void *arg)
{
    register uint32_t r0 __asm("r0") = op;
    register const void *r1 __asm("r1") = arg;
    __asm volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void board_write(const char *s)
{
    semihost(SYS_WRITE0, s);
}

static void write_hex(uint64_t v, int digits)
{
    static const char hex[] = "0123456789abcdef";
    char buf[17];
    for (int i = digits - 1; i >= 0; --i) {
        buf[i] = hex[v & 0xFu];
        v >>= 4;
    }
    buf[digits] = '\0';
    board_write(buf);
}

void board_write_hex_double(double x)
{
    uint64_t bits;
    memcpy(&bits, &x, sizeof bits);
    write_hex(bits, 16);
}

void board_write_hex_float(float x)
{
    uint32_t bits;
    memcpy(&bits, &x, sizeof bits);
    write_hex(bits, 8);
}

void board_write_hex_u32(uint32_t v)
{
    write_hex(v, 8);
}

void board_write_int(long v)
{
    char buf[24];
    char *p = buf + sizeof buf;
    unsigned long u = v < 0 ? 0ul - (unsigned long)v : (unsigned long)v;
    *--p = '\0';
    do {
        *--p = (char)('0' + u % 10u);
        u /= 10u;
    } while (u != 0u);
    if (v < 0) {
        *--p = '-';
    }
    board_write(p);
}

/* SYS_EXIT_EXTENDED (semihosting v2) carries the exit status; QEMU honours it for 32-bit
 * ARM guests. Plain SYS_EXIT on 32-bit ARM takes only the reason in r1, which QEMU maps to
 * status 0 (ApplicationExit) or 1 (anything else): it is the fallback if the extended call
 * returns, so a failure is never reported as success. */
void board_exit(int code)
{
    uint32_t block[2] = {ADP_Stopped_ApplicationExit, (uint32_t)code};
    semihost(SYS_EXIT_EXTENDED, block);
    semihost(SYS_EXIT, (const void *)(uintptr_t)(code == 0 ? ADP_Stopped_ApplicationExit
                                                           : ADP_Stopped_RunTimeErrorUnknown));
    for (;;) {
        __asm volatile("wfi");
    }
}

/* ---- cycle counter: SysTick on the processor clock, wraps counted by its interrupt ---- */

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define SYST_RELOAD 0x00FFFFFFu
#define SCB_ICSR (*(volatile uint32_t *)0xE000ED04u)
#define ICSR_PENDSTSET (1u << 26)
#define ICSR_PENDSTCLR (1u << 25)

static volatile uint32_t systick_wraps;

void SysTick_Handler(void)
{
    systick_wraps++;
}

void board_cycles_start(void)
{
    SYST_CSR = 0;
    SYST_RVR = SYST_RELOAD;
    SYST_CVR = 0;
    SYST_CSR = 0x7u; /* ENABLE | TICKINT | CLKSOURCE = processor clock */
    /* The counter reads 0 until its first tick loads SYST_RELOAD: wait for that, then start
     * the count with no wrap recorded or pending. */
    while (SYST_CVR == 0u) {
    }
    __asm volatile("cpsid i" ::: "memory");
    SCB_ICSR = ICSR_PENDSTCLR;
    systick_wraps = 0;
    __asm volatile("cpsie i" ::: "memory");
}

uint64_t board_cycles(void)
{
    uint32_t primask;
    __asm volatile("mrs %0, primask\n\tcpsid i" : "=r"(primask)::"memory");
    uint32_t wraps = systick_wraps;
    uint32_t value = SYST_CVR;
    /* A wrap whose interrupt is still pending (interrupts are masked here, and QEMU takes
     * them only between translation blocks) is counted here; the counter is read again so
     * that the value is the one after that wrap. */
    if (SCB_ICSR & ICSR_PENDSTSET) {
        wraps++;
        value = SYST_CVR;
    }
    __asm volatile("msr primask, %0" ::"r"(primask) : "memory");
    /* SysTick counts down from SYST_RELOAD to 0, then reloads. */
    return (uint64_t)wraps * (SYST_RELOAD + 1u) + (SYST_RELOAD - value);
}

/* ---- newlib system calls ---- */

/* printf and friends end in _write: send the bytes out with SYS_WRITE0, in chunks. */
int _write(int fd, const char *buf, int len)
{
    (void)fd;
    char chunk[65];
    int done = 0;
    while (done < len) {
        int n = len - done < 64 ? len - done : 64;
        memcpy(chunk, buf + done, (size_t)n);
        chunk[n] = '\0';
        board_write(chunk);
        done += n;
    }
    return len;
}

/* malloc's heap: the linker script's fixed region [__HeapBase, __HeapLimit). */
extern char __HeapBase[], __HeapLimit[];

void *_sbrk(ptrdiff_t increment)
{
    static char *brk = __HeapBase;
    if (increment > __HeapLimit - brk || increment < __HeapBase - brk) {
        errno = ENOMEM;
        return (void *)-1;
    }
    char *old = brk;
    brk += increment;
    return old;
}
