/* The per-message work of reading an MCAP chunk through its message indexes, in C:
 * traces/chunks.py calls these through ctypes, which lets go of the GIL for the
 * call, so the reader's worker threads scan chunks side by side.  The numpy code in
 * traces/chunks.py does the same checks and copies where this library is not built;
 * the tests hold both to the same answers.
 *
 * A chunk's records are MCAP records back to back (https://mcap.dev/spec).  A
 * Message record is: opcode 0x05 (1 byte), record length (u64), channel (u16),
 * sequence (u32), log time (u64), publish time (u64), payload; all little endian.
 * A message index is (log time, offset) pairs, both u64, one per message of a
 * channel in the chunk; they are read where they lie in the file's bytes, which
 * need not be aligned, hence memcpy.
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#if defined(_WIN32)
#define EXPORT __declspec(dllexport)
#else
#define EXPORT __attribute__((visibility("default")))
#endif

enum { MESSAGE = 0x05, RECORD_HEAD = 9, MESSAGE_HEAD = 23, PAYLOAD_START = 31 };

/* What scan_check found; traces/chunks.py raises the matching error. */
enum { OK = 0, INDEX_MISMATCH = 1, NOT_TILED = 2, NO_MEMORY = 3 };

/* One channel's message index in a chunk. */
typedef struct {
    const uint8_t *pairs; /* n (log time [ns], offset [bytes]) pairs, u64 each, as stored */
    int64_t n;
    int64_t channel;
    int64_t length; /* out: the records' common length field, or -1 where they differ */
} Index;

typedef struct {
    uint64_t start, end; /* [bytes] a record's first byte and the byte after it */
} Span;

static uint64_t u64(const uint8_t *p) {
    uint64_t v;
    memcpy(&v, p, 8); /* MCAP is little endian, as every platform fmpy supports */
    return v;
}

static uint16_t u16(const uint8_t *p) {
    uint16_t v;
    memcpy(&v, p, 2);
    return v;
}

static int by_start(const void *a, const void *b) {
    uint64_t x = ((const Span *)a)->start, y = ((const Span *)b)->start;
    return (x > y) - (x < y);
}

/* Each entry of ``index`` must point at a Message record of its channel and log
 * time whose head lies inside the chunk; the spans of the records go to ``spans``. */
static int check_index(const uint8_t *records, uint64_t size, Index *index, Span *spans) {
    index->length = 0;
    for (int64_t i = 0; i < index->n; i++) {
        uint64_t time = u64(index->pairs + 16 * i), at = u64(index->pairs + 16 * i + 8);
        if (at > size || size - at < MESSAGE_HEAD)
            return INDEX_MISMATCH;
        const uint8_t *head = records + at;
        if (head[0] != MESSAGE || u16(head + 9) != index->channel || u64(head + 15) != time)
            return INDEX_MISMATCH;
        uint64_t length = u64(head + 1);
        if (i == 0)
            index->length = (int64_t)length;
        else if ((int64_t)length != index->length)
            index->length = -1;
        /* a length past the chunk's end shows as a span past it, so as untiled */
        spans[i].start = at;
        spans[i].end = length > size ? UINT64_MAX : at + RECORD_HEAD + length;
    }
    return OK;
}

/* Whether bytes position..stop are whole records, none of them a Message. */
static int other_records(const uint8_t *records, uint64_t position, uint64_t stop) {
    while (position < stop) {
        if (stop - position < RECORD_HEAD || records[position] == MESSAGE)
            return 0;
        uint64_t length = u64(records + position + 1);
        if (length > stop - position - RECORD_HEAD)
            return 0;
        position += RECORD_HEAD + length;
    }
    return position == stop;
}

/* Sorts one index's spans by start, where they are not already (writers list a
 * channel's messages in the order they wrote them). */
static void sort_spans(Span *spans, int64_t n) {
    for (int64_t i = 1; i < n; i++)
        if (spans[i - 1].start > spans[i].start) {
            qsort(spans, (size_t)n, sizeof(Span), by_start);
            return;
        }
}

/* The indexed messages and the records between them (schemas and channels, which other
 * writers put in chunks) must tile the chunk: a message no index lists would only be
 * seen by a record-by-record read.  ``spans`` holds each index's spans in turn, sorted;
 * they are walked in order of start by merging the indexes, ``next[j]`` and ``stop[j]``
 * bounding what is left of index j. */
static int check_tiled(const uint8_t *records, uint64_t size, const Span *spans,
                       int64_t *next, const int64_t *stop, int64_t count) {
    uint64_t position = 0;
    for (;;) {
        int64_t best = -1;
        for (int64_t j = 0; j < count; j++)
            if (next[j] < stop[j] && (best < 0 || spans[next[j]].start < spans[next[best]].start))
                best = j;
        if (best < 0)
            break;
        Span span = spans[next[best]++];
        if (span.start < position) /* overlapping messages */
            return NOT_TILED;
        if (span.start > position && !other_records(records, position, span.start))
            return NOT_TILED;
        position = span.end;
        if (position > size)
            return NOT_TILED;
    }
    return position == size || other_records(records, position, size) ? OK : NOT_TILED;
}

/* Checks a chunk's ``records`` (``size`` bytes) against its ``count`` message
 * indexes, and sets each index's common record length.  Returns OK, or
 * INDEX_MISMATCH with *bad the number of the index that does not match, NOT_TILED,
 * or NO_MEMORY. */
EXPORT int scan_check(const uint8_t *records, uint64_t size, Index *indexes, int64_t count,
                      int64_t *bad) {
    int64_t total = 0;
    for (int64_t j = 0; j < count; j++)
        total += indexes[j].n;
    Span *spans = malloc((size_t)(total ? total : 1) * sizeof(Span));
    int64_t *bounds = malloc((size_t)(count ? 2 * count : 1) * sizeof(int64_t));
    int status = spans && bounds ? OK : NO_MEMORY;
    int64_t *next = bounds, *stop = bounds + count, at = 0;
    for (int64_t j = 0; j < count && status == OK; at += indexes[j].n, j++) {
        status = check_index(records, size, &indexes[j], spans + at);
        sort_spans(spans + at, indexes[j].n);
        next[j] = at;
        stop[j] = at + indexes[j].n;
        *bad = j;
    }
    if (status == OK)
        status = check_tiled(records, size, spans, next, stop, count);
    free(spans);
    free(bounds);
    return status;
}

/* One run of consecutive bytes a reader keeps of each payload. */
typedef struct {
    int64_t column; /* where it goes in a row */
    int64_t first;  /* [bytes] where it starts in the payload */
    int64_t length; /* [bytes] */
} Run;

/* For each of the n messages of ``pairs`` (checked by scan_check): the log time into
 * times[i] and the ``runs`` of its payload into row i of ``rows`` (``width`` bytes a
 * row).  The ``fixed`` runs of each payload are compared with ``template`` (a run's
 * column is where it starts in the template): returns the number of messages where
 * they differ.  The caller has checked that all runs lie inside the payloads. */
EXPORT int64_t scan_gather(const uint8_t *records, const uint8_t *pairs, int64_t n,
                           const Run *runs, int64_t count, uint8_t *rows, int64_t width,
                           int64_t *times, const Run *fixed, int64_t fixed_count,
                           const uint8_t *template) {
    int64_t differing = 0;
    for (int64_t i = 0; i < n; i++) {
        const uint8_t *payload = records + u64(pairs + 16 * i + 8) + PAYLOAD_START;
        uint8_t *row = rows + i * width;
        for (int64_t r = 0; r < count; r++)
            memcpy(row + runs[r].column, payload + runs[r].first, (size_t)runs[r].length);
        int differs = 0;
        for (int64_t r = 0; r < fixed_count; r++)
            differs |= memcmp(template + fixed[r].column, payload + fixed[r].first,
                              (size_t)fixed[r].length) != 0;
        differing += differs;
        times[i] = (int64_t)u64(pairs + 16 * i);
    }
    return differing;
}
