/* QEMU's mps2-an386 (`info mtree`): 4 MiB SSRAM1 at 0x0, where the image is loaded and the
   vector table sits; 4 MiB SSRAM2/3 at 0x20000000 for .data, .bss and the stack; 16 MiB PSRAM
   at 0x21000000 for the heap. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
  PSRAM : ORIGIN = 0x21000000, LENGTH = 16M
}

SECTIONS
{
  .heap (NOLOAD) : ALIGN(8)
  {
    *(.heap .heap.*);
  } > PSRAM
} INSERT AFTER .uninit;

/* The stack may grow down to the end of the statics in RAM (the heap is in PSRAM). */
_stack_end = __euninit;
