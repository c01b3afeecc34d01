/* SAM3X8E (Arduino Due): 512 KB flash at 0x80000, 96 KB SRAM at 0x20070000
   (SRAM0 64 KB and SRAM1 32 KB, contiguous through this alias). Stack at
   the top of SRAM. Used by device/tools/firmware-check.sh. */
MEMORY
{
  FLASH (rx)  : ORIGIN = 0x00080000, LENGTH = 512K
  RAM   (rwx) : ORIGIN = 0x20070000, LENGTH = 96K
}
INCLUDE common.ld
