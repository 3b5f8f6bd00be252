/* Issue 7 item 10: flash wear. A commit writes flash only when the stored config changes; a token
 * bucket (WS_STORE_BURST writes, one more per WS_STORE_REFILL_S) bounds the write rate without refusing
 * a commit: commits beyond it are applied at once and stored later, coalesced into one write of the
 * newest config (STATUS.config_source = STORE_PENDING until then). The store runs in the service point
 * between steps; steps the port could not run on time (a stalled store, a late loop) are counted in
 * STATUS.missed_steps. */
#include <string.h>

#include "fake_hal.h"
#include "ws_app.h"
#include "ws_store.h"
#include "ws_test.h"

static ws_app_t app;
static uint32_t t_us;

static void commit_value(uint16_t seq, uint16_t key, float value)
{
    uint8_t p[WS_MSG_CONFIG_SET_LEN];
    ws_msg_config_set_t m = {.key = key, .value = value, .flags = 0};
    ws_msg_config_set_pack(&m, p);
    uint8_t wire[WS_FRAME_WIRE_MAX];
    size_t n = ws_frame_encode(WS_MSG_CONFIG_SET_ID, seq, 0, p, sizeof(p), wire, sizeof(wire));
    ws_app_rx(&app, wire, n);
}

/* One loop iteration of ws_run: step at t_us, then the store service. */
static void run_step(void)
{
    hal_sample_t s;
    memset(&s, 0, sizeof(s));
    s.time_us = t_us;
    s.accel_raw[2] = 2048;
    fake_hal.now_us = t_us;
    if (fake_hal.tx_len > sizeof(fake_hal.tx) / 2u) {
        fake_hal.tx_len = 0; /* keep the capture from filling up on long runs */
    }
    ws_app_step(&app, &s);
    ws_app_service(&app);
    t_us += WS_STEP_PERIOD_US;
}

/* The STATUS of the last status period: runs one more period first. */
static ws_msg_status_t last_status(void)
{
    fake_hal.tx_len = 0;
    for (uint32_t k = 0; k < ws_config_defaults.status_period_steps; k++) {
        run_step();
    }
    return fake_hal_last_status();
}

static float stored_leg_length(void)
{
    ws_store_t s;
    uint8_t image[WS_CONFIG_IMAGE_LEN];
    ws_config_t c;
    if (ws_store_load(&s, image) != WS_STORE_LOADED || ws_config_deserialize(&c, image) != 0) {
        return -1.0f;
    }
    return c.leg_length_mm;
}

static void boot(void)
{
    fake_hal_reset();
    t_us = 20000;
    ws_app_init(&app, t_us);
    run_step();
}

WS_TEST(store_writes_only_on_change)
{
    boot();
    commit_value(1, WS_CFG_IR_Y_MM, 100.0f); /* the default: nothing to store */
    run_step();
    WS_CHECK(fake_hal.flash_programs == 0);
    commit_value(2, WS_CFG_IR_Y_MM, 90.0f);
    run_step();
    WS_CHECK(fake_hal.flash_programs == 1);
    commit_value(3, WS_CFG_IR_Y_MM, 90.0f); /* the same again */
    commit_value(4, WS_CFG_COMMIT, 0.0f);   /* nothing staged */
    run_step();
    WS_CHECK(fake_hal.flash_programs == 1);
    /* back and forth within one step: the running config equals the stored one, nothing written */
    commit_value(5, WS_CFG_IR_Y_MM, 80.0f);
    commit_value(6, WS_CFG_IR_Y_MM, 90.0f);
    run_step();
    WS_CHECK(fake_hal.flash_programs == 1 && app.cfg.ir_y_mm == 90.0f);
}

WS_TEST(store_rate_is_bounded_and_commits_coalesce_never_refused)
{
    boot();
    /* a host loop: one commit per step for 10 s */
    int acks = 0;
    for (uint16_t k = 0; k < 500; k++) {
        size_t before = fake_hal.tx_len;
        commit_value(k, WS_CFG_LEG_LENGTH_MM, 200.0f + (float)k * 0.5f);
        size_t pos = before;
        ws_frame_t f;
        while (fake_hal_next_frame(&pos, &f)) {
            acks += f.msg_id == WS_MSG_ACK_ID;
        }
        run_step();
        WS_CHECK(app.cfg.leg_length_mm == 200.0f + (float)k * 0.5f); /* applied at once */
    }
    WS_CHECK(acks == 500);
    WS_CHECK(fake_hal.flash_programs == (int)WS_STORE_BURST);
    ws_msg_status_t st = last_status();
    WS_CHECK(st.config_source == WS_CONFIG_SOURCE_STORE_PENDING && st.config_writes == WS_STORE_BURST);
    /* one refill later the newest config is written, once */
    const uint32_t steps_per_token = WS_STORE_REFILL_S * 1000000u / WS_STEP_PERIOD_US;
    for (uint32_t k = 0; k < steps_per_token; k++) {
        run_step();
    }
    WS_CHECK(fake_hal.flash_programs == (int)WS_STORE_BURST + 1);
    WS_CHECK(stored_leg_length() == 200.0f + 499.0f * 0.5f);
    st = last_status();
    WS_CHECK(st.config_source == WS_CONFIG_SOURCE_STORED && st.config_writes == WS_STORE_BURST + 1);
    /* sustained: at most one write per refill period whatever the host does */
    for (uint32_t k = 0; k < 3u * steps_per_token; k++) {
        commit_value((uint16_t)k, WS_CFG_LEG_LENGTH_MM, 300.0f + (float)(k % 2u));
        run_step();
    }
    WS_CHECK(fake_hal.flash_programs <= (int)WS_STORE_BURST + 1 + 3);
}

WS_TEST(store_failure_is_reported_and_retried)
{
    boot();
    fake_hal.flash_ok = 0;
    commit_value(1, WS_CFG_IR_Y_MM, 90.0f);
    ws_msg_status_t st = last_status();
    WS_CHECK(app.cfg.ir_y_mm == 90.0f && st.config_source == WS_CONFIG_SOURCE_STORE_PENDING);
    WS_CHECK((st.fault_flags & WS_FAULT_CONFIG_STORE_FAILED) != 0);
    fake_hal.flash_ok = 1;
    const uint32_t steps_per_token = WS_STORE_REFILL_S * 1000000u / WS_STEP_PERIOD_US;
    for (uint32_t k = 0; k < steps_per_token + 1u; k++) {
        run_step();
    }
    WS_CHECK(fake_hal.flash_programs >= 1);
    ws_app_init(&app, t_us); /* reboot: the config was stored after all */
    WS_CHECK(app.config_source == WS_CONFIG_SOURCE_STORED && app.cfg.ir_y_mm == 90.0f);
}

WS_TEST(missed_steps_are_counted_in_status)
{
    boot();
    run_step();
    t_us += 4u * WS_STEP_PERIOD_US + 3000u; /* the port could not run 4 steps (a flash erase) */
    ws_msg_status_t st = last_status();
    WS_CHECK(st.missed_steps == 4u);
}
