/* Memory of QEMU's RISC-V virt board as the replay program uses it: DRAM from 0x80000000
 * (where the board's reset vector jumps with -bios none), code in its first 4 MB, data,
 * bss and the stack in the next 4 MB. picolibc's picolibc.ld lays out the sections and
 * its crt0 (semihosting variant) starts the program; the stack takes the top STACK_SIZE
 * bytes of RAM. */
__flash = 0x80000000;
__flash_size = 4M;
__ram = 0x80400000;
__ram_size = 4M;
__stack_size = 16K;
INCLUDE picolibc.ld
__stack_limit = __stack - __stack_size;
