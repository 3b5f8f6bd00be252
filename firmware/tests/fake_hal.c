/* A HAL for host unit tests: captures link output, scriptable config store and clock. */
#include "fake_hal.h"

#include <string.h>

fake_hal_t fake_hal;

void fake_hal_reset(void)
{
    memset(&fake_hal, 0, sizeof(fake_hal));
    memset(fake_hal.flash, 0xFF, sizeof(fake_hal.flash));
    fake_hal.flash_ok = 1;
    fake_hal.flash_cut_after = -1;
}

void hal_init(void) {}
uint32_t hal_time_us(void) { return fake_hal.now_us; }
bool hal_wait_step(hal_sample_t *s) { (void)s; return false; }
void hal_step_done(const hal_sample_t *s) { (void)s; }
size_t hal_link_read(uint8_t *buf, size_t cap) { (void)buf; (void)cap; return 0; }

void hal_link_write(const uint8_t *buf, size_t len)
{
    for (size_t i = 0; i < len && fake_hal.tx_len < sizeof(fake_hal.tx); i++) {
        fake_hal.tx[fake_hal.tx_len++] = buf[i];
    }
}

uint32_t hal_flash_sector_bytes(void) { return FAKE_FLASH_SECTOR_BYTES; }

bool hal_flash_read(uint8_t sector, uint32_t offset, uint8_t *buf, uint32_t len)
{
    if (sector >= 2 || offset > FAKE_FLASH_SECTOR_BYTES || len > FAKE_FLASH_SECTOR_BYTES - offset) {
        return false;
    }
    memcpy(buf, fake_hal.flash + sector * FAKE_FLASH_SECTOR_BYTES + offset, len);
    return true;
}

/* One byte of an erase or a program; false once the power is cut. */
static int touch(void)
{
    if (fake_hal.flash_dead) {
        return 0;
    }
    if (fake_hal.flash_cut_after >= 0 && fake_hal.flash_bytes_touched >= fake_hal.flash_cut_after) {
        fake_hal.flash_dead = 1;
        return 0;
    }
    fake_hal.flash_bytes_touched++;
    return 1;
}

bool hal_flash_erase(uint8_t sector)
{
    if (!fake_hal.flash_ok || sector >= 2) {
        return false;
    }
    fake_hal.flash_erases++;
    for (uint32_t i = 0; i < FAKE_FLASH_SECTOR_BYTES; i++) {
        if (!touch()) {
            return false;
        }
        fake_hal.flash[sector * FAKE_FLASH_SECTOR_BYTES + i] = 0xFF;
    }
    return true;
}

bool hal_flash_program(uint8_t sector, uint32_t offset, const uint8_t *buf, uint32_t len)
{
    if (!fake_hal.flash_ok || sector >= 2 || offset % 256u != 0 || len != 256u ||
        offset > FAKE_FLASH_SECTOR_BYTES - len) {
        return false;
    }
    fake_hal.flash_programs++;
    for (uint32_t i = 0; i < len; i++) {
        if (!touch()) {
            return false;
        }
        fake_hal.flash[sector * FAKE_FLASH_SECTOR_BYTES + offset + i] &= buf[i];
    }
    return true;
}

uint8_t hal_board_node_id(void) { return fake_hal.board_node_id; }

bool hal_can_available(void) { return fake_hal.can_enabled != 0; }

bool hal_can_write(const ws_can_frame_t *frame)
{
    if (fake_hal.can_count >= sizeof(fake_hal.can) / sizeof(fake_hal.can[0])) {
        return false;
    }
    fake_hal.can[fake_hal.can_count++] = *frame;
    return true;
}

bool hal_can_read(ws_can_frame_t *frame)
{
    if (fake_hal.can_rx_pos >= fake_hal.can_rx_count) {
        return false;
    }
    *frame = fake_hal.can_rx[fake_hal.can_rx_pos++];
    return true;
}

bool hal_can_bus_off(void) { return fake_hal.can_bus_off != 0; }
void hal_can_recover(void) { fake_hal.can_recoveries++; }
uint32_t hal_link_tx_dropped_bytes(void) { return fake_hal.link_tx_dropped; }

void hal_watchdog_kick(void) {}

int fake_hal_next_frame(size_t *pos, ws_frame_t *out)
{
    ws_frame_decoder_t d;
    ws_frame_decoder_init(&d);
    while (*pos < fake_hal.tx_len) {
        if (ws_frame_decoder_push(&d, fake_hal.tx[(*pos)++], out)) {
            return 1;
        }
    }
    return 0;
}

ws_msg_status_t fake_hal_last_status(void)
{
    size_t pos = 0;
    ws_frame_t f, last = {0};
    while (fake_hal_next_frame(&pos, &f)) {
        if (f.msg_id == WS_MSG_STATUS_ID) {
            last = f;
        }
    }
    ws_msg_status_t st;
    ws_msg_status_unpack(&st, last.payload);
    return st;
}
