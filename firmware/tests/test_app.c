/* The application layer: boot STATUS, the 50 Hz STATE stream, command handling, CAN mirroring. */
#include <string.h>

#include "fake_hal.h"
#include "ws_app.h"
#include "ws_store.h"
#include "ws_test.h"

static ws_app_t app; /* large: static */

static hal_sample_t sample_at(uint32_t t_us)
{
    hal_sample_t s;
    memset(&s, 0, sizeof(s));
    s.time_us = t_us;
    for (int i = 0; i < 4; i++) {
        s.ir_adc[i] = 1500;
    }
    s.accel_raw[2] = 2048;
    return s;
}

static void send_to_app(uint8_t msg_id, uint16_t seq, const uint8_t *payload, size_t len)
{
    uint8_t wire[WS_FRAME_WIRE_MAX];
    size_t n = ws_frame_encode(msg_id, seq, 0, payload, len, wire, sizeof(wire));
    ws_app_rx(&app, wire, n);
}

WS_TEST(app_boot_status_then_state_each_step)
{
    fake_hal_reset();
    ws_app_init(&app, 1000);
    for (uint32_t k = 0; k < 3; k++) {
        hal_sample_t s = sample_at(1000 + k * 20000);
        ws_app_step(&app, &s);
    }
    size_t pos = 0;
    ws_frame_t f;
    WS_CHECK(fake_hal_next_frame(&pos, &f) && f.msg_id == WS_MSG_STATUS_ID && f.seq == 0 && f.time_us == 1000);
    ws_msg_status_t st;
    ws_msg_status_unpack(&st, f.payload);
    WS_CHECK(st.protocol_hash == WS_PROTOCOL_HASH && st.config_source == WS_CONFIG_SOURCE_DEFAULTS);
    for (uint32_t k = 0; k < 3; k++) {
        WS_CHECK(fake_hal_next_frame(&pos, &f) && f.msg_id == WS_MSG_STATE_ID);
        ws_msg_state_t m;
        ws_msg_state_unpack(&m, f.payload);
        WS_CHECK(m.step == k && f.seq == k + 1 && f.time_us == 1000 + k * 20000);
        WS_CHECK(m.ir_adc == 1500 && m.accel_raw[2] == 2048);
    }
}

WS_TEST(app_config_set_get_nack_keeps_old_value)
{
    fake_hal_reset();
    ws_app_init(&app, 0);
    uint8_t p[WS_MSG_CONFIG_SET_LEN];
    ws_msg_config_set_t set = {.key = WS_CFG_STATE_RATE_DIV, .value = 2.0f, .flags = 0};
    ws_msg_config_set_pack(&set, p);
    send_to_app(WS_MSG_CONFIG_SET_ID, 7, p, sizeof(p));
    set.value = 0.0f; /* out of range */
    ws_msg_config_set_pack(&set, p);
    send_to_app(WS_MSG_CONFIG_SET_ID, 8, p, sizeof(p));
    ws_app_service(&app); /* the store, between steps */
    WS_CHECK(app.cfg.state_rate_div == 2);
    WS_CHECK(fake_hal.flash_programs == 1);
    size_t pos = 0;
    ws_frame_t f;
    WS_CHECK(fake_hal_next_frame(&pos, &f) && f.msg_id == WS_MSG_STATUS_ID);
    WS_CHECK(fake_hal_next_frame(&pos, &f) && f.msg_id == WS_MSG_ACK_ID);
    ws_msg_ack_t ack;
    ws_msg_ack_unpack(&ack, f.payload);
    WS_CHECK(ack.seq == 7 && ack.msg_id == WS_MSG_CONFIG_SET_ID && ack.key == WS_CFG_STATE_RATE_DIV);
    WS_CHECK(fake_hal_next_frame(&pos, &f) && f.msg_id == WS_MSG_NACK_ID);
    ws_msg_nack_t nack;
    ws_msg_nack_unpack(&nack, f.payload);
    WS_CHECK(nack.seq == 8 && nack.reason == WS_NACK_OUT_OF_RANGE);
    /* With a divider of 2, STATE goes out every other step. */
    int states = 0;
    for (uint32_t k = 0; k < 10; k++) {
        hal_sample_t s = sample_at(k * 20000);
        ws_app_step(&app, &s);
    }
    while (fake_hal_next_frame(&pos, &f)) {
        states += f.msg_id == WS_MSG_STATE_ID;
    }
    WS_CHECK(states == 5);
}

WS_TEST(app_corrupt_store_falls_back_to_defaults_and_says_so)
{
    fake_hal_reset();
    ws_config_t cfg = ws_config_defaults;
    cfg.state_rate_div = 3;
    uint8_t image[WS_CONFIG_IMAGE_LEN];
    ws_config_serialize(&cfg, image);
    ws_store_t store;
    WS_CHECK(ws_store_load(&store, image) == WS_STORE_EMPTY);
    ws_config_serialize(&cfg, image);
    WS_CHECK(ws_store_save(&store, image));
    ws_app_init(&app, 0);
    WS_CHECK(app.config_source == WS_CONFIG_SOURCE_STORED && app.cfg.state_rate_div == 3);
    fake_hal.flash[WS_CONFIG_IMAGE_LEN - 1] ^= 0x40; /* one flipped bit in flash */
    ws_app_init(&app, 0);
    WS_CHECK(app.config_source == WS_CONFIG_SOURCE_DEFAULTS_CORRUPT_STORE);
    WS_CHECK(app.cfg.state_rate_div == ws_config_defaults.state_rate_div);
    /* ... and STATUS says so, with the CONFIG_DEFAULTS fault bit. */
    size_t pos = 0;
    ws_frame_t f = {0};
    ws_frame_t last = {0};
    while (fake_hal_next_frame(&pos, &f)) {
        last = f;
    }
    ws_msg_status_t st;
    ws_msg_status_unpack(&st, last.payload);
    WS_CHECK(last.msg_id == WS_MSG_STATUS_ID && st.config_source == WS_CONFIG_SOURCE_DEFAULTS_CORRUPT_STORE);
    WS_CHECK((st.fault_flags & WS_FAULT_CONFIG_DEFAULTS) != 0);
}

WS_TEST(app_unknown_and_bad_host_frames)
{
    fake_hal_reset();
    ws_app_init(&app, 0);
    uint8_t junk[] = {0x05, 0x01, 0x02, 0x03, 0x04, 0x00}; /* COBS-valid, too short */
    ws_app_rx(&app, junk, sizeof(junk));
    uint8_t pay[WS_MSG_ACK_LEN] = {0};
    send_to_app(WS_MSG_ACK_ID, 3, pay, sizeof(pay)); /* valid frame the MCU does not take */
    size_t pos = 0;
    ws_frame_t f;
    WS_CHECK(fake_hal_next_frame(&pos, &f) && f.msg_id == WS_MSG_STATUS_ID);
    WS_CHECK(fake_hal_next_frame(&pos, &f) && f.msg_id == WS_MSG_NACK_ID);
    ws_msg_nack_t nack;
    ws_msg_nack_unpack(&nack, f.payload);
    WS_CHECK(nack.reason == WS_NACK_UNSUPPORTED && nack.msg_id == WS_MSG_ACK_ID);
    WS_CHECK(app.rx.errors[WS_FRAME_ERR_TRUNCATED] == 1 && app.rx_frames == 0 && app.rx_unsupported == 1);
}

WS_TEST(app_mirrors_telemetry_on_can_with_node_id)
{
    fake_hal_reset();
    fake_hal.can_enabled = 1;
    ws_app_init(&app, 0);
    app.cfg.node_id = 2;
    hal_sample_t s = sample_at(20000);
    ws_app_step(&app, &s);
    WS_CHECK(fake_hal.can_count == 0); /* queued: the parts go out after the step */
    ws_app_can_poll(&app);
    WS_CHECK(fake_hal.can_count == 0); /* a step that sent a STATUS (the boot one) sends no parts */
    ws_app_can_poll(&app);
    WS_CHECK(fake_hal.can_count == WS_APP_CAN_TX_PER_STEP);
    ws_app_can_poll(&app);
    /* boot STATUS (node 1 at that moment) + one STATE on node 2 */
    WS_CHECK(fake_hal.can_count == WS_MSG_STATUS_CAN_PARTS + WS_MSG_STATE_CAN_PARTS);
    WS_CHECK(fake_hal.can[0].id == ws_can_id(WS_MSG_STATUS_ID, 0, 1) && fake_hal.can[0].data[0] == 0);
    const ws_can_frame_t *first_state = &fake_hal.can[WS_MSG_STATUS_CAN_PARTS];
    WS_CHECK(first_state->id == ws_can_id(WS_MSG_STATE_ID, 0, 2));
    WS_CHECK(first_state->data[0] == 1);                   /* seq of the STATE frame */
    WS_CHECK(ws_get_u32(first_state->data + 1) == 20000u); /* time leads part 0 */
}

/* Issue 11's step budget: at most WS_APP_CAN_TX_PER_STEP telemetry frames per step and none in a
 * STATUS step, yet every part of every message reaches the bus, in sequence order, each message's parts
 * together, and the queue catches up (nothing dropped over 12 s). The reference is ws_can_encode of
 * the same frames the serial link carried. */
WS_TEST(app_can_parts_spread_over_steps_none_lost_in_order)
{
    fake_hal_reset();
    fake_hal.can_enabled = 1;
    ws_app_init(&app, 0);
    size_t total = 0;
    uint32_t status_steps = 0;
    for (uint32_t k = 0; k < 600; k++) { /* 12 s: the fake's 64 KB serial log holds it */
        hal_sample_t s = sample_at(20000u * (k + 1u));
        ws_app_step(&app, &s);
        const int status_step = app.can_tx_hold;
        size_t before = fake_hal.can_count;
        ws_app_can_poll(&app);
        size_t sent = fake_hal.can_count - before;
        WS_CHECK(sent <= WS_APP_CAN_TX_PER_STEP);
        if (status_step) {
            WS_CHECK(sent == 0);
            status_steps++;
        }
        /* the fake's frame log is finite: check and forget what went out so far at message bounds */
        if (fake_hal.can_count > 400 && app.can_cur_next == app.can_cur_parts) {
            total += fake_hal.can_count;
            fake_hal.can_count = 0;
        }
    }
    for (int i = 0; i < 5; i++) {
        ws_app_can_poll(&app); /* drain */
    }
    total += fake_hal.can_count;
    WS_CHECK(status_steps == 1u + 600u / app.cfg.status_period_steps); /* + the boot STATUS */
    WS_CHECK(app.can_tx_dropped == 0 && app.canq_len == 0);
    /* every frame sent on serial (STATE, STATUS, STANCE_EVENT) went out on CAN: parts per message */
    WS_CHECK(app.tx_frames > 600u && fake_hal.tx_len < sizeof(fake_hal.tx));
    size_t frames = 0;
    size_t pos = 0;
    ws_frame_t f;
    while (fake_hal_next_frame(&pos, &f)) {
        const ws_can_element_t *el;
        unsigned parts;
        if (ws_can_layout(f.msg_id, &el, &parts) != 0) {
            frames += parts;
        }
    }
    WS_CHECK(total == frames);
}

/* Parts leave in sequence order, one message's parts together, across the quota boundary. */
WS_TEST(app_can_parts_leave_in_sequence_order)
{
    fake_hal_reset();
    fake_hal.can_enabled = 1;
    ws_app_init(&app, 0);
    app.cfg.status_period_steps = 20; /* STATUS mid-run twice, within the fake's 512-frame log */
    for (uint32_t k = 0; k < 45; k++) {
        hal_sample_t s = sample_at(20000u * (k + 1u));
        ws_app_step(&app, &s);
        ws_app_can_poll(&app);
    }
    for (int i = 0; i < 5; i++) {
        ws_app_can_poll(&app);
    }
    uint8_t seq = 0;
    size_t i = 0;
    while (i < fake_hal.can_count) {
        const uint8_t msg_id = (uint8_t)(fake_hal.can[i].id >> 12);
        const ws_can_element_t *el;
        unsigned parts;
        WS_CHECK(ws_can_layout(msg_id, &el, &parts) != 0 && i + parts <= fake_hal.can_count);
        if (i + parts > fake_hal.can_count) {
            break;
        }
        for (unsigned p = 0; p < parts; p++) {
            WS_CHECK(i + p < fake_hal.can_count && fake_hal.can[i + p].id == ws_can_id(msg_id, (uint8_t)p, 1));
            WS_CHECK(fake_hal.can[i + p].data[0] == seq);
        }
        seq++;
        i += parts;
    }
    WS_CHECK(seq == (uint8_t)app.tx_seq && fake_hal.can_count < 512u);
}

WS_TEST(app_board_node_id_overrides_config)
{
    fake_hal_reset();
    fake_hal.board_node_id = 2;
    ws_app_init(&app, 0);
    WS_CHECK(app.cfg.node_id == 2);
    fake_hal.board_node_id = 0;
    ws_app_init(&app, 0);
    WS_CHECK(app.cfg.node_id == ws_config_defaults.node_id);
}

WS_TEST(app_flags_a_sample_that_did_not_advance)
{
    fake_hal_reset();
    ws_app_init(&app, 0);
    hal_sample_t s = sample_at(20000);
    ws_app_step(&app, &s);
    ws_app_step(&app, &s); /* the same sample again */
    s.time_us = 40000;
    ws_app_step(&app, &s);
    size_t pos = 0;
    ws_frame_t f;
    uint16_t flags[3];
    int n = 0;
    while (fake_hal_next_frame(&pos, &f)) {
        if (f.msg_id == WS_MSG_STATE_ID && n < 3) {
            ws_msg_state_t m;
            ws_msg_state_unpack(&m, f.payload);
            flags[n++] = m.fault_flags;
        }
    }
    WS_CHECK(n == 3);
    WS_CHECK((flags[0] & WS_FAULT_NO_SAMPLE) == 0);
    WS_CHECK((flags[1] & WS_FAULT_NO_SAMPLE) != 0);
    WS_CHECK((flags[2] & WS_FAULT_NO_SAMPLE) == 0);
}

static void config_set(uint16_t seq, uint16_t key, float value, uint8_t flags)
{
    uint8_t p[WS_MSG_CONFIG_SET_LEN];
    ws_msg_config_set_t m = {.key = key, .value = value, .flags = flags};
    ws_msg_config_set_pack(&m, p);
    send_to_app(WS_MSG_CONFIG_SET_ID, seq, p, sizeof(p));
}

/* The reply to the request with sequence number `seq`: 1 ACK, 0 NACK (reason in *reason), -1 none. */
static int reply_to(uint16_t seq, uint8_t *reason)
{
    size_t pos = 0;
    ws_frame_t f;
    int r = -1;
    while (fake_hal_next_frame(&pos, &f)) {
        if (f.msg_id == WS_MSG_ACK_ID) {
            ws_msg_ack_t a;
            ws_msg_ack_unpack(&a, f.payload);
            if (a.seq == seq) {
                r = 1;
            }
        } else if (f.msg_id == WS_MSG_NACK_ID) {
            ws_msg_nack_t n;
            ws_msg_nack_unpack(&n, f.payload);
            if (n.seq == seq) {
                r = 0;
                *reason = n.reason;
            }
        }
    }
    return r;
}

/* Issue 7 item 1: a refused staged SET drops the whole staged set (later staged SETs and the COMMIT of
 * that transaction are refused too), and a transaction (begin flag, or an immediate SET) starts from the
 * running configuration, whatever a killed client left staged. */
WS_TEST(app_refused_staged_set_leaves_nothing_staged)
{
    fake_hal_reset();
    ws_app_init(&app, 0);
    uint8_t reason = 0;
    config_set(1, WS_CFG_LEG_LENGTH_MM, 250.0f, WS_CONFIG_SET_FLAG_STAGE | WS_CONFIG_SET_FLAG_BEGIN);
    config_set(2, WS_CFG_N_LEGS, 99.0f, WS_CONFIG_SET_FLAG_STAGE);
    WS_CHECK(reply_to(1, &reason) == 1 && reply_to(2, &reason) == 0 && reason == WS_NACK_OUT_OF_RANGE);
    config_set(3, WS_CFG_IR_Y_MM, 90.0f, WS_CONFIG_SET_FLAG_STAGE);
    config_set(4, WS_CFG_COMMIT, 0.0f, 0);
    WS_CHECK(reply_to(3, &reason) == 0 && reason == WS_NACK_ABORTED);
    WS_CHECK(reply_to(4, &reason) == 0 && reason == WS_NACK_ABORTED);
    WS_CHECK(app.cfg.leg_length_mm == 180.0f && app.cfg.ir_y_mm == 100.0f);
    /* an unrelated immediate SET afterwards stores only itself */
    config_set(5, WS_CFG_IR_Y_MM, 101.0f, 0);
    ws_app_service(&app);
    WS_CHECK(reply_to(5, &reason) == 1);
    WS_CHECK(app.cfg.leg_length_mm == 180.0f && app.cfg.ir_y_mm == 101.0f);
    ws_config_t stored;
    ws_store_t store;
    uint8_t image[WS_CONFIG_IMAGE_LEN];
    WS_CHECK(ws_store_load(&store, image) == WS_STORE_LOADED);
    WS_CHECK(ws_config_deserialize(&stored, image) == 0 && stored.leg_length_mm == 180.0f);
    /* a killed client's leftovers: staged, never committed; the next transaction begins clean */
    config_set(6, WS_CFG_LEG_LENGTH_MM, 270.0f, WS_CONFIG_SET_FLAG_STAGE | WS_CONFIG_SET_FLAG_BEGIN);
    config_set(7, WS_CFG_IR_X_MM, 5.0f, WS_CONFIG_SET_FLAG_STAGE | WS_CONFIG_SET_FLAG_BEGIN);
    config_set(8, WS_CFG_COMMIT, 0.0f, 0);
    WS_CHECK(reply_to(8, &reason) == 1);
    WS_CHECK(app.cfg.leg_length_mm == 180.0f && app.cfg.ir_x_mm == 5.0f);
    config_set(9, WS_CFG_LEG_LENGTH_MM, 280.0f, WS_CONFIG_SET_FLAG_STAGE | WS_CONFIG_SET_FLAG_BEGIN);
    config_set(10, WS_CFG_IR_X_MM, 6.0f, 0); /* an immediate SET is a transaction of its own */
    WS_CHECK(app.cfg.leg_length_mm == 180.0f && app.cfg.ir_x_mm == 6.0f);
}

/* Issue 7 item 9: a valid frame the MCU cannot use is NACKed UNSUPPORTED and counted in rx_errors
 * (not rx_frames); rx_errors saturates at 65,535, as the spec says, instead of wrapping. */
static uint32_t rx_errors_in_next_status(void)
{
    fake_hal.tx_len = 0;
    for (uint32_t k = 0; k < ws_config_defaults.status_period_steps; k++) {
        hal_sample_t s = sample_at(app.now_us + 20000u);
        ws_app_step(&app, &s);
    }
    return fake_hal_last_status().rx_errors;
}

WS_TEST(app_unusable_frames_are_rx_errors_saturating)
{
    fake_hal_reset();
    ws_app_init(&app, 0);
    uint8_t pay[WS_MSG_STATE_LEN] = {0};
    send_to_app(WS_MSG_STATE_ID, 3, pay, sizeof(pay));
    uint8_t reason = 0;
    WS_CHECK(reply_to(3, &reason) == 0 && reason == WS_NACK_UNSUPPORTED);
    WS_CHECK(app.rx_frames == 0);
    app.rx.errors[WS_FRAME_ERR_CRC] = 70000u;
    for (uint32_t k = 0; k < ws_config_defaults.status_period_steps; k++) {
        hal_sample_t s = sample_at(20000u * (k + 1u));
        ws_app_step(&app, &s);
    }
    ws_msg_status_t st = fake_hal_last_status();
    WS_CHECK(st.rx_errors == 0xFFFFu && st.rx_frames == 0);
    app.rx.errors[WS_FRAME_ERR_CRC] = 100u;
    WS_CHECK(rx_errors_in_next_status() == 101u);
}
