/*
 * mcap_index.c - the Message Index records of one MCAP chunk (cosim/mcap_log.py, ChunkedWriter).
 *
 * For records i = 0..n-1 of a chunk (channels[i], log times[i], offsets[i] inside the chunk's
 * uncompressed records), one Message Index record per channel, in the order of each channel's first
 * record (the order of mcap.Writer's): opcode 0x07, record length (8 bytes), channel (uint16), the
 * byte length of the entries (uint32), then (log time, offset) as two uint64 per record of the
 * channel, in record order. found_channels[k] and found_at[k] receive each record's channel and its
 * offset from `at` (the file offset the first one will be written at); *n_found their number.
 *
 * No heap: channel ids below MAX_CHANNELS. Returns the bytes written, -1 when cap is too small, -2 for
 * a channel id of MAX_CHANNELS or more (the caller's numpy path takes those) or a negative count.
 */
#include <stdint.h>
#include <string.h>

#define INDEX_API __attribute__((visibility("default")))

enum { MESSAGE_INDEX_OPCODE = 0x07, INDEX_HEAD = 15, ENTRY = 16, MAX_CHANNELS = 256 };

INDEX_API long mcap_message_indexes(long n, const uint16_t *channels, const int64_t *times, const int64_t *offsets,
                                    int64_t at, char *out, long cap, uint16_t *found_channels, int64_t *found_at,
                                    int *n_found) {
    uint16_t order[MAX_CHANNELS];
    int16_t slot[MAX_CHANNELS]; /* channel id -> its place in order, -1 before its first record */
    long count[MAX_CHANNELS], fill[MAX_CHANNELS];
    int k = 0;
    if (n < 0) return -2;
    memset(slot, -1, sizeof slot);
    for (long i = 0; i < n; i++) {
        if (channels[i] >= MAX_CHANNELS) return -2;
        int c = slot[channels[i]];
        if (c < 0) {
            c = slot[channels[i]] = (int16_t)k++;
            order[c] = channels[i];
            count[c] = 0;
        }
        count[c]++;
    }
    long pos = 0;
    for (int c = 0; c < k; c++) {
        fill[c] = pos + INDEX_HEAD;
        pos += INDEX_HEAD + ENTRY * count[c];
    }
    if (pos > cap) return -1;
    for (int c = 0; c < k; c++) {
        char *head = out + fill[c] - INDEX_HEAD;
        uint32_t bytes = (uint32_t)(ENTRY * count[c]);
        uint64_t length = 6 + (uint64_t)bytes;
        head[0] = MESSAGE_INDEX_OPCODE;
        memcpy(head + 1, &length, 8);
        memcpy(head + 9, &order[c], 2);
        memcpy(head + 11, &bytes, 4);
        found_channels[c] = order[c];
        found_at[c] = at + fill[c] - INDEX_HEAD;
    }
    for (long i = 0; i < n; i++) {
        int c = slot[channels[i]];
        memcpy(out + fill[c], &times[i], 8);
        memcpy(out + fill[c] + 8, &offsets[i], 8);
        fill[c] += ENTRY;
    }
    *n_found = k;
    return pos;
}
