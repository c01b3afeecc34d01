/* QEMU mps2-an385 (Cortex-M3): code in SSRAM1 at 0, data in SSRAM2 at
   0x20000000. Sizes kept to the Due's so a link that fits here fits there. */
MEMORY
{
  FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 512K
  RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 96K
}
INCLUDE common.ld
