#ifndef FAKE_HAL_H
#define FAKE_HAL_H

#include "hal.h"
#include "ws_frame.h"
#include "ws_messages.h"

#define FAKE_FLASH_SECTOR_BYTES 1024u /* 4 slots per sector */

typedef struct {
    uint32_t now_us;
    uint8_t tx[65536]; /* everything written to the link */
    size_t tx_len;
    /* config flash: two sectors, NOR-like (program ANDs), power can be cut after any byte */
    uint8_t flash[2 * FAKE_FLASH_SECTOR_BYTES];
    int flash_ok;              /* 0: every erase / program fails */
    long flash_cut_after;      /* bytes an erase or program may still touch before power is lost; -1 never */
    int flash_dead;            /* power lost: every flash operation fails until the test revives it */
    long flash_bytes_touched;  /* bytes erased or programmed */
    int flash_erases;
    int flash_programs;
    int can_enabled;
    uint8_t board_node_id;
    ws_can_frame_t can[512]; /* everything written to CAN */
    size_t can_count;
    ws_can_frame_t can_rx[64]; /* frames hal_can_read() hands out, in order */
    size_t can_rx_count;
    size_t can_rx_pos;
    int can_bus_off;
    int can_recoveries;
    uint32_t link_tx_dropped;
} fake_hal_t;

extern fake_hal_t fake_hal;
void fake_hal_reset(void);
/* Decode the next frame written to the link from byte offset *pos; 1 if one was found. */
int fake_hal_next_frame(size_t *pos, ws_frame_t *out);
/* The last STATUS written to the link (all fields 0 if there is none). */
ws_msg_status_t fake_hal_last_status(void);

#endif
