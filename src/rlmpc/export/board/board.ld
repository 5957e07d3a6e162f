/* Linker script of the rlmpc board harness: QEMU's mps2-an386 (Cortex-M4F).
 *
 * Code and read-only data in FLASH (0x00000000, 4 MB), .data copied to RAM by the
 * reset handler, .bss cleared by it. A fixed 32 KB heap (for malloc via _sbrk) follows .bss,
 * and a 32 KB stack sits at the top of RAM. The link fails when they do not fit.
 */
MEMORY
{
  FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}

__stack_size = 0x8000;
__heap_size  = 0x8000;

ENTRY(Reset_Handler)

SECTIONS
{
  .text :
  {
    KEEP(*(.isr_vector))
    *(.text*)
    KEEP(*(.init))
    KEEP(*(.fini))
    *(.rodata*)
    KEEP(*(.eh_frame*))
  } > FLASH

  .ARM.extab : { *(.ARM.extab* .gnu.linkonce.armextab.*) } > FLASH

  .ARM.exidx :
  {
    __exidx_start = .;
    *(.ARM.exidx* .gnu.linkonce.armexidx.*)
    __exidx_end = .;
  } > FLASH

  .init_arrays :
  {
    . = ALIGN(4);
    PROVIDE_HIDDEN(__preinit_array_start = .);
    KEEP(*(.preinit_array))
    PROVIDE_HIDDEN(__preinit_array_end = .);
    PROVIDE_HIDDEN(__init_array_start = .);
    KEEP(*(SORT(.init_array.*)))
    KEEP(*(.init_array))
    PROVIDE_HIDDEN(__init_array_end = .);
  } > FLASH

  . = ALIGN(4);
  __etext = .;

  .data : AT (__etext)
  {
    . = ALIGN(4);
    __data_start__ = .;
    *(.data*)
    . = ALIGN(4);
    __data_end__ = .;
  } > RAM

  .bss (NOLOAD) :
  {
    . = ALIGN(4);
    __bss_start__ = .;
    *(.bss*)
    *(COMMON)
    . = ALIGN(4);
    __bss_end__ = .;
  } > RAM

  /* The heap is a range, not a section, so that arm-none-eabi-size reports only the
   * program's own RAM in .data and .bss. */
  __HeapBase = ALIGN(__bss_end__, 8);
  PROVIDE(end = __HeapBase);
  PROVIDE(_end = __HeapBase);
  __HeapLimit = __HeapBase + __heap_size;

  __StackTop   = ORIGIN(RAM) + LENGTH(RAM);
  __StackLimit = __StackTop - __stack_size;
  PROVIDE(__stack = __StackTop);

  ASSERT(__StackLimit >= __HeapLimit, "RAM overflowed: data + bss + heap + stack exceed 4 MB")
}
