/* The per-message work of reading an MCAP chunk through its message indexes, in C,
 * in one walk over each index: traces/_scan.py calls scan_chunk through ctypes, which
 * lets go of the GIL for the call, so the reader's worker threads scan chunks side by
 * side.  The numpy code in traces/_scan.py does the same checks and copies where this
 * library is not built; the tests hold both to the same answers.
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

/* What scan_chunk found; traces/_scan.py raises the matching error. */
enum { OK = 0, INDEX_MISMATCH = 1, NOT_TILED = 2, OTHER_SIZE = 3, NO_MEMORY = 4 };

/* One run of consecutive bytes a reader keeps of each payload. */
typedef struct {
    int64_t column; /* where it goes in a row */
    int64_t first;  /* [bytes] where it starts in the payload */
    int64_t length; /* [bytes] */
} Run;

/* Where a channel's messages go, and the bytes that fix their layout. */
typedef struct {
    int64_t size; /* [bytes] the payload every message must have */
    const Run *runs;
    int64_t run_count;
    uint8_t *rows; /* a row of ``width`` bytes per message of the channel, in all chunks */
    int64_t width;
    int64_t *times; /* [ns] a log time per message */
    /* payload bytes fixed_start.. (fixed_span of them) must equal ``template`` where
     * ``mask`` is 0xff (the counts and string lengths of a CDR layout) */
    int64_t fixed_start, fixed_span;
    const uint8_t *template, *mask;
} Gather;

/* One channel's message index in a chunk. */
typedef struct {
    const uint8_t *pairs; /* n (log time [ns], offset [bytes]) pairs, u64 each, as stored */
    int64_t n;
    int64_t channel;
    const Gather *gather; /* NULL where the channel is only checked */
    int64_t row;          /* the row of the channel's first message in this chunk */
    int64_t length;       /* out: the records' common length field, or -1 where they differ */
    int64_t first, last;  /* out: the entries of the earliest log time and of the latest */
    int64_t differing;    /* out: messages gathered whose fixed bytes differ */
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

/* n bytes from src to dst: whole words, then bytes (a run is a few words, and a call
 * of memcpy per run and message cost more than the copy) */
static void copy(uint8_t *dst, const uint8_t *src, int64_t n) {
    int64_t k = 0;
    for (; k + 8 <= n; k += 8)
        memcpy(dst + k, src + k, 8);
    for (; k < n; k++)
        dst[k] = src[k];
}

/* Whether the payload's fixed bytes differ from the template's: a masked compare,
 * a word at a time. */
static int differs(const uint8_t *payload, const Gather *g) {
    const uint8_t *p = payload + g->fixed_start;
    uint64_t any = 0;
    int64_t k = 0;
    for (; k + 8 <= g->fixed_span; k += 8)
        any |= (u64(p + k) ^ u64(g->template + k)) & u64(g->mask + k);
    for (; k < g->fixed_span; k++)
        any |= (uint64_t)((p[k] ^ g->template[k]) & g->mask[k]);
    return any != 0;
}

/* Message i of a gathered channel: its kept runs into its row, its log time, and
 * whether its fixed bytes differ. */
static void gather_one(const uint8_t *payload, const Gather *g, int64_t row, uint64_t time,
                       Index *index) {
    uint8_t *to = g->rows + row * g->width;
    for (int64_t r = 0; r < g->run_count; r++)
        copy(to + g->runs[r].column, payload + g->runs[r].first, g->runs[r].length);
    g->times[row] = (int64_t)time;
    index->differing += differs(payload, g);
}

/* Each entry of ``index`` must point at a Message record of its channel and log
 * time whose head lies inside the chunk; the spans of the records go to ``spans``.
 * A gathered channel's messages are gathered in the same walk, while their record
 * is in cache; *other_size is set where one has another payload size than the
 * Gather's. */
static int walk_index(const uint8_t *records, uint64_t size, Index *index, Span *spans,
                      int *other_size) {
    const Gather *g = index->gather;
    uint64_t earliest = UINT64_MAX, latest = 0;
    index->length = index->first = index->last = index->differing = 0;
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
        if (time < earliest)
            earliest = time, index->first = i;
        if (time >= latest)
            latest = time, index->last = i;
        if (g == NULL || *other_size)
            continue;
        if (length != (uint64_t)g->size + PAYLOAD_START - RECORD_HEAD ||
            spans[i].end > size) {
            *other_size = 1;
            continue;
        }
        gather_one(head + PAYLOAD_START, g, index->row + i, time, index);
    }
    return OK;
}

/* More message indexes than this in a chunk are not merged (a walk over them all per
 * message) but sorted together (N log N), as a chunk of many channels needs. */
enum { MERGED_AT_MOST = 8 };

/* The sizes of Run, Gather and Index [bytes], which traces/_scan.py compares with its
 * own before the first call: a stale library would read other fields. */
EXPORT void scan_sizes(int64_t sizes[3]) {
    sizes[0] = (int64_t)sizeof(Run);
    sizes[1] = (int64_t)sizeof(Gather);
    sizes[2] = (int64_t)sizeof(Index);
}

/* Checks a chunk's ``records`` (``size`` bytes) against its ``count`` message
 * indexes, sets each index's common record length and its earliest and latest
 * entries, and gathers the messages of the indexes that have a Gather.  Returns OK;
 * or INDEX_MISMATCH with *bad the number of the index that does not match; or
 * NOT_TILED; or OTHER_SIZE where a gathered message has another payload size; or
 * NO_MEMORY.  Only OK leaves the gathered rows whole. */
EXPORT int scan_chunk(const uint8_t *records, uint64_t size, Index *indexes, int64_t count,
                      int64_t *bad) {
    int64_t total = 0;
    for (int64_t j = 0; j < count; j++)
        total += indexes[j].n;
    Span *spans = malloc((size_t)(total ? total : 1) * sizeof(Span));
    int64_t *bounds = malloc((size_t)(count ? 2 * count : 1) * sizeof(int64_t));
    int status = spans && bounds ? OK : NO_MEMORY, other_size = 0;
    int64_t *next = bounds, *stop = bounds + count, at = 0;
    for (int64_t j = 0; j < count && status == OK; at += indexes[j].n, j++) {
        status = walk_index(records, size, &indexes[j], spans + at, &other_size);
        sort_spans(spans + at, indexes[j].n);
        next[j] = at;
        stop[j] = at + indexes[j].n;
        *bad = j;
    }
    if (status == OK && count > MERGED_AT_MOST) {
        qsort(spans, (size_t)total, sizeof(Span), by_start);
        next[0] = 0, stop[0] = total;
    }
    if (status == OK)
        status = check_tiled(records, size, spans, next, stop,
                             count > MERGED_AT_MOST ? 1 : count);
    if (status == OK && other_size)
        status = OTHER_SIZE;
    free(spans);
    free(bounds);
    return status;
}

/* The records of a file or a chunk without indexes, for traces/_layout.py: from
 * *position, while below stop and at most capacity of them, each record's opcode, first
 * byte and length field go into the arrays.  A DataEnd record (0x0F) is the last one
 * taken: the summary after it is not data.  Returns how many were taken, *position
 * then being after the last; or -1 when the record at *position runs past stop. */
EXPORT int64_t walk_records(const uint8_t *buffer, uint64_t stop, uint64_t *position,
                            uint8_t *opcodes, uint64_t *starts, uint64_t *lengths,
                            int64_t capacity) {
    int64_t n = 0;
    uint64_t at = *position;
    while (n < capacity && at + RECORD_HEAD <= stop) {
        uint64_t length = u64(buffer + at + 1);
        if (length > stop - at - RECORD_HEAD)
            return -1;
        opcodes[n] = buffer[at];
        starts[n] = at;
        lengths[n] = length;
        n++;
        at += RECORD_HEAD + length;
        *position = at;
        if (buffer[starts[n - 1]] == 0x0F)
            break;
    }
    return n;
}

/* For traces/_layout.py: the kept bytes of n payloads of one size, at starts[i] in
 * buffer, into rows of ``width`` bytes: each run of consecutive kept bytes copied at
 * once (the numpy fallback indexes every byte). */
EXPORT void gather_payloads(const uint8_t *buffer, const int64_t *starts, int64_t n,
                            const Run *runs, int64_t run_count, uint8_t *rows,
                            int64_t width) {
    for (int64_t i = 0; i < n; i++)
        for (int64_t r = 0; r < run_count; r++)
            copy(rows + i * width + runs[r].column, buffer + starts[i] + runs[r].first,
                 runs[r].length);
}
