/* The lattice overlap kernel of mocap_torch.scores.kernel.lattice_overlap ("nearest" or "bilinear" lookups), in C.

   Work comes in tiles of one camera and B particles (OpenMP threads over the tiles). The particles of a
   tile are the innermost, fixed-size arrays, so the compiler vectorises the arithmetic over them. The
   union of parts is what makes the tensor path slow: every point of every part is tested against every
   other part, L^2 work per particle and camera. Here a pair of parts is tested only where, for some
   particle of the tile, their bounding boxes overlap (elsewhere no point of one lies in the other).
   The arithmetic follows the tensor path operation by operation, in float32 (no fused multiply-add:
   built with -ffp-contract=off), so that the points land on the same pixels; the sums are kept in
   double. Within a tested pair, a station of one part skips the other where none of its points can lie in
   the other's box (reach()). The lanes' loops are written without branches (and built with
   -fno-trapping-math) so that gcc vectorises them. Compiled and loaded by mocap_torch/scores/native/__init__.py (ctypes, no torch headers). */

#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define MAX_PARTS 64
#define B 16 /* particles per tile */

typedef struct {
    float ax[B], ay[B], bx[B], by[B], r0[B], r1[B], z0[B], z1[B], w[B];
    float ex[B], ey[B], len2[B];                  /* axis vector; its squared length (>= 1e-9), inside test */
    float length[B], ux[B], uy[B], total[B];      /* the lattice's frame */
    float x0[B], x1[B], y0[B], y1[B];             /* bounding box (largest radius), pixels */
    int present;                                  /* some particle of the tile has the part */
} Part;

static inline float clampf(float x, float lo, float hi) { return x < lo ? lo : (x > hi ? hi : x); }

/* image (H, W) at the pixel nearest (x, y), round half to even as torch.round; off the image: outside. Without
   a branch (pixel 0 read and dropped off the image), so that the lanes' loops vectorise as one gather; int
   indices: a plane has fewer than 2^31 pixels. */
static inline float read_nearest(const float *img, int H, int W, float x, float y, float outside) {
    float u = nearbyintf(x), v = nearbyintf(y);
    int in = (u >= 0.0f) & (u <= (float)(W - 1)) & (v >= 0.0f) & (v <= (float)(H - 1));
    float value = img[in ? (int)v * W + (int)u : 0];
    return in ? value : outside;
}

/* image (H, W) at (x, y) by bilinear interpolation of its four pixels around it, as torch's grid_sample
   (align_corners=True) reads ``image - outside`` with zeros padding, plus ``outside``: a neighbour off the
   image adds nothing to the difference. Without a branch, as read_nearest. */
static inline float read_bilinear(const float *img, int H, int W, float x, float y, float outside) {
    float fx = floorf(x), fy = floorf(y);
    float e = x - fx, n = y - fy; /* towards the east (x + 1) and south (y + 1) neighbours */
    int u0 = (int)clampf(fx, -2.0f, (float)W), v0 = (int)clampf(fy, -2.0f, (float)H);
    int u1 = u0 + 1, v1 = v0 + 1;
    int iu0 = (u0 >= 0) & (u0 < W), iu1 = (u1 >= 0) & (u1 < W), iv0 = (v0 >= 0) & (v0 < H), iv1 = (v1 >= 0) & (v1 < H);
    float nw = img[(iu0 & iv0) ? v0 * W + u0 : 0], ne = img[(iu1 & iv0) ? v0 * W + u1 : 0];
    float sw = img[(iu0 & iv1) ? v1 * W + u0 : 0], se = img[(iu1 & iv1) ? v1 * W + u1 : 0];
    nw = (iu0 & iv0) ? nw - outside : 0.0f; ne = (iu1 & iv0) ? ne - outside : 0.0f;
    sw = (iu0 & iv1) ? sw - outside : 0.0f; se = (iu1 & iv1) ? se - outside : 0.0f;
    return nw * ((1.0f - e) * (1.0f - n)) + ne * (e * (1.0f - n)) + sw * ((1.0f - e) * n) + se * (e * n) + outside;
}

/* cover[b] += presence of part q where it holds point (x[b], y[b]) (the tensor path's covered()) */
static inline void add_cover(const Part *q, const float *x, const float *y, float margin, float *cover) {
    int meet = 0; /* no point of the tile in q's box: q covers none of them */
#pragma omp simd reduction(|:meet)
    for (int b = 0; b < B; ++b) meet |= (x[b] >= q->x0[b]) & (x[b] <= q->x1[b]) & (y[b] >= q->y0[b]) & (y[b] <= q->y1[b]);
    if (!meet) return;
#pragma omp simd
    for (int b = 0; b < B; ++b) {
        float t = ((x[b] - q->ax[b]) * q->ex[b] + (y[b] - q->ay[b]) * q->ey[b]) / q->len2[b];
        t = clampf(t, 0.0f, 1.0f);
        float dx = x[b] - (q->ax[b] + t * q->ex[b]), dy = y[b] - (q->ay[b] + t * q->ey[b]);
        float r = q->r0[b] + t * (q->r1[b] - q->r0[b]) - margin;
        float rr = (r * r) * (r > 0.0f ? 1.0f : 0.0f);
        cover[b] += ((dx * dx + dy * dy) < rr) ? q->w[b] : 0.0f;
    }
}

/* Bit i set where some particle of the tile can have a point of part p at station i of n (along the axis, at
   (i + 0.5) / n, as station() places them) in part q's box: the points of a station lie within the larger
   radius of p of its centre on the axis, so elsewhere q holds none of them and is not tested there. The
   centre is computed as station() computes it; the reach is widened a little against rounding. */
static inline uint64_t reach(const Part *p, const Part *q, int n, const float *rl) {
    if (n > 64) return ~(uint64_t)0;
    uint64_t bits = 0;
    for (int i = 0; i < n; ++i) {
        float along = ((float)i + 0.5f) / (float)n;
        int meet = 0;
#pragma omp simd reduction(|:meet)
        for (int b = 0; b < B; ++b) {
            float ell = along * p->total[b] - p->r0[b];
            float cx = p->ax[b] + ell * p->ux[b], cy = p->ay[b] + ell * p->uy[b];
            meet |= (cx + rl[b] >= q->x0[b]) & (cx - rl[b] <= q->x1[b]) & (cy + rl[b] >= q->y0[b]) & (cy - rl[b] <= q->y1[b]);
        }
        if (meet) bits |= (uint64_t)1 << i;
    }
    return bits;
}

/* the parts of ``near`` whose bit ``i`` is set in ``mask``, into ``sel``; returns how many */
static inline int select_near(const int *near, const uint64_t *mask, int n_near, int i, int *sel) {
    int n = 0;
    for (int k = 0; k < n_near; ++k)
        if ((mask[k] >> i) & 1) sel[n++] = near[k];
    return n;
}

/* cover[b]: how many of the parts ``near`` (their presence summed) hold the tile's points */
static inline void covers(const Part *parts, const int *near, int n_near, const float *x, const float *y, float margin, float *cover) {
    for (int b = 0; b < B; ++b) cover[b] = 0.0f;
    for (int k = 0; k < n_near; ++k) add_cover(&parts[near[k]], x, y, margin, cover);
}

/* wt[b] = 0 where a known obstacle stands in front of part p's point (0.15 m margin, as the tensor path) */
static inline void hide_occluded(const Part *p, const float *O, int H, int W, const float *x, const float *y, const float *frac, float *wt) {
    float keep[B]; /* apart from wt: gcc vectorises the gather only where no store may alias what it reads */
    for (int b = 0; b < B; ++b) {
        float z = p->z0[b] + frac[b] * (p->z1[b] - p->z0[b]);
        keep[b] = read_nearest(O, H, W, x[b], y[b], INFINITY) > z - 0.15f ? 1.0f : 0.0f;
    }
    for (int b = 0; b < B; ++b) wt[b] = wt[b] * keep[b];
}

/* the points of capsule_lattice() (mocap_torch.render.raster) at one station ``along`` and offset ``across`` */
static inline void station(const Part *p, float along, float across, float n_along, float across_cell, float *x, float *y, float *area,
                           float *frac) {
#pragma omp simd
    for (int b = 0; b < B; ++b) {
        float ell = along * p->total[b] - p->r0[b];
        float f = clampf(ell / p->length[b], 0.0f, 1.0f);
        float r = p->r0[b] + f * (p->r1[b] - p->r0[b]);
        float before = -ell > 0.0f ? -ell : 0.0f;
        float after = (ell - p->length[b]) > 0.0f ? (ell - p->length[b]) : 0.0f;
        float c0 = p->r0[b] * p->r0[b] - before * before, c1 = p->r1[b] * p->r1[b] - after * after;
        float w_cap0 = sqrtf(c0 > 0.0f ? c0 : 0.0f), w_cap1 = sqrtf(c1 > 0.0f ? c1 : 0.0f);
        float w = before > 0.0f ? w_cap0 : (after > 0.0f ? w_cap1 : r);
        float cx = p->ax[b] + ell * p->ux[b], cy = p->ay[b] + ell * p->uy[b];
        float off = across * w;
        x[b] = cx - off * p->uy[b];
        y[b] = cy + off * p->ux[b];
        area[b] = (p->total[b] / n_along) * across_cell * w;
        frac[b] = f;
    }
}

/* caps (8, V, L, P): ax, ay, bx, by, r0, r1, z0, z1; present (V, L, P); sil, dist, occ (V, H, W) or NULL;
   inter, area, dsum, count (V, P), written where their sums are asked for; bilinear: the silhouette and distance
   read by read_bilinear (the tensor path's "bilinear" lookups; the obstacles stay nearest, as there), else by
   read_nearest. Returns 0, or -1 if L is too large. */
int mocap_lattice_overlap(const float *caps, const float *present, const float *sil, const float *dist, const float *occ,
                          int V, int L, int P, int H, int W, float max_distance, int n_along, int n_across, int n_outline,
                          int pixel, int chamfer, int use_union, int bilinear, int threads,
                          float *inter, float *area, float *dsum, float *count) {
    if (L > MAX_PARTS) return -1;
    const int64_t VLP = (int64_t)V * L * P, LP = (int64_t)L * P, HW = (int64_t)H * W;
    const int tiles = (P + B - 1) / B;
    const float across_cell = (float)(2.0 / (double)n_across);
#pragma omp parallel for num_threads(threads) schedule(dynamic, 4)
    for (int64_t vt = 0; vt < (int64_t)V * tiles; ++vt) {
        const int v = (int)(vt / tiles), p0 = (int)(vt % tiles) * B;
        const int nb = P - p0 < B ? P - p0 : B;
        Part parts[MAX_PARTS];
        for (int l = 0; l < L; ++l) {
            Part *q = &parts[l];
            const int64_t o = (int64_t)v * LP + (int64_t)l * P + p0;
            q->present = 0;
            for (int b = 0; b < B; ++b) {
                const int bb = b < nb ? b : 0; /* lanes past the last particle copy the first, with no presence */
                q->ax[b] = caps[0 * VLP + o + bb]; q->ay[b] = caps[1 * VLP + o + bb];
                q->bx[b] = caps[2 * VLP + o + bb]; q->by[b] = caps[3 * VLP + o + bb];
                q->r0[b] = caps[4 * VLP + o + bb]; q->r1[b] = caps[5 * VLP + o + bb];
                q->z0[b] = caps[6 * VLP + o + bb]; q->z1[b] = caps[7 * VLP + o + bb];
                q->w[b] = b < nb ? present[o + bb] : 0.0f;
                q->present |= q->w[b] != 0.0f;
            }
            for (int b = 0; b < B; ++b) {
                q->ex[b] = q->bx[b] - q->ax[b]; q->ey[b] = q->by[b] - q->ay[b];
                float l2 = q->ex[b] * q->ex[b] + q->ey[b] * q->ey[b];
                q->len2[b] = l2 > 1e-9f ? l2 : 1e-9f;
                float len = sqrtf(l2);
                q->length[b] = len > 1e-6f ? len : 1e-6f;
                q->ux[b] = q->ex[b] / q->length[b]; q->uy[b] = q->ey[b] / q->length[b];
                q->total[b] = q->r0[b] + q->length[b] + q->r1[b];
                float rmax = (q->r0[b] > q->r1[b] ? q->r0[b] : q->r1[b]) + 1e-3f; /* a hair wider: the box only rejects */
                int none = !(rmax > 0.0f) || q->w[b] == 0.0f;                   /* no radius or absent: covers nothing */
                q->x0[b] = none ? INFINITY : (q->ax[b] < q->bx[b] ? q->ax[b] : q->bx[b]) - rmax;
                q->x1[b] = none ? -INFINITY : (q->ax[b] > q->bx[b] ? q->ax[b] : q->bx[b]) + rmax;
                q->y0[b] = none ? INFINITY : (q->ay[b] < q->by[b] ? q->ay[b] : q->by[b]) - rmax;
                q->y1[b] = none ? -INFINITY : (q->ay[b] > q->by[b] ? q->ay[b] : q->by[b]) + rmax;
            }
        }
        const float *S = sil ? sil + v * HW : NULL, *D = dist ? dist + v * HW : NULL, *O = occ ? occ + v * HW : NULL;
        double s_inter[B] = {0}, s_area[B] = {0}, s_d[B] = {0}, s_n[B] = {0};
        float x[B], y[B], a[B], frac[B], cover[B], wt[B];
        for (int l = 0; l < L; ++l) {
            const Part *p = &parts[l];
            if (!p->present) continue;
            int near[MAX_PARTS], n_near = 0; /* the parts whose box meets this one's for some particle */
            if (use_union) {
                for (int j = 0; j < L; ++j) {
                    const Part *q = &parts[j];
                    if (j == l || !q->present) continue;
                    int meet = 0;
                    for (int b = 0; b < B; ++b)
                        meet |= (q->x0[b] <= p->x1[b]) & (q->x1[b] >= p->x0[b]) & (q->y0[b] <= p->y1[b]) & (q->y1[b] >= p->y0[b]);
                    if (meet) near[n_near++] = j;
                }
            }
            /* per near part, the stations whose points can lie in it (the rest skip it: it adds 0 there) */
            uint64_t near_pix[MAX_PARTS], near_out[MAX_PARTS];
            int sel[MAX_PARTS], n_sel;
            if (n_near) {
                float rl[B];
                for (int b = 0; b < B; ++b) {
                    float r0 = fabsf(p->r0[b]), r1 = fabsf(p->r1[b]);
                    rl[b] = (r0 > r1 ? r0 : r1) * 1.001f + 1e-2f;
                }
                for (int k = 0; k < n_near; ++k) {
                    near_pix[k] = pixel ? reach(p, &parts[near[k]], n_along, rl) : 0;
                    near_out[k] = chamfer ? reach(p, &parts[near[k]], n_outline, rl) : 0;
                }
            }
            if (pixel) {
                for (int ia = 0; ia < n_along; ++ia) {
                    float along = ((float)ia + 0.5f) / (float)n_along;
                    n_sel = select_near(near, near_pix, n_near, ia, sel);
                    for (int ic = 0; ic < n_across; ++ic) {
                        float across = -1.0f + (2.0f * (float)ic + 1.0f) / (float)n_across;
                        station(p, along, across, (float)n_along, across_cell, x, y, a, frac);
                        for (int b = 0; b < B; ++b) wt[b] = a[b] * p->w[b];
                        if (O) hide_occluded(p, O, H, W, x, y, frac, wt);
                        if (n_sel) {
                            covers(parts, sel, n_sel, x, y, 0.0f, cover);
                            for (int b = 0; b < B; ++b) wt[b] = wt[b] / (1.0f + cover[b]);
                        }
                        if (bilinear) { /* scalar: gcc does not vectorise the four gathers */
                            for (int b = 0; b < B; ++b) {
                                s_area[b] += wt[b];
                                s_inter[b] += read_bilinear(S, H, W, x[b], y[b], 0.0f) * wt[b];
                            }
                        } else {
#pragma omp simd /* every lane: those past the last particle have no presence, and their sums are not written */
                            for (int b = 0; b < B; ++b) {
                                s_area[b] += wt[b];
                                s_inter[b] += read_nearest(S, H, W, x[b], y[b], 0.0f) * wt[b];
                            }
                        }
                    }
                }
            }
            if (chamfer) {
                for (int it = 0; it < n_outline; ++it) {
                    float along = ((float)it + 0.5f) / (float)n_outline;
                    n_sel = select_near(near, near_out, n_near, it, sel);
                    for (int side = 0; side < 2; ++side) {
                        station(p, along, side == 0 ? 1.0f : -1.0f, (float)n_outline, 2.0f, x, y, a, frac);
                        for (int b = 0; b < B; ++b) wt[b] = p->w[b];
                        if (O) hide_occluded(p, O, H, W, x, y, frac, wt);
                        if (n_sel) {
                            covers(parts, sel, n_sel, x, y, 1.0f, cover);
                            for (int b = 0; b < B; ++b) wt[b] = cover[b] == 0.0f ? wt[b] : 0.0f;
                        }
                        if (bilinear) {
                            for (int b = 0; b < B; ++b) {
                                s_d[b] += read_bilinear(D, H, W, x[b], y[b], max_distance) * wt[b];
                                s_n[b] += wt[b];
                            }
                        } else {
#pragma omp simd
                            for (int b = 0; b < B; ++b) {
                                s_d[b] += read_nearest(D, H, W, x[b], y[b], max_distance) * wt[b];
                                s_n[b] += wt[b];
                            }
                        }
                    }
                }
            }
        }
        for (int b = 0; b < nb; ++b) {
            const int64_t i = (int64_t)v * P + p0 + b;
            if (pixel) { inter[i] = (float)s_inter[b]; area[i] = (float)s_area[b]; }
            if (chamfer) { dsum[i] = (float)s_d[b]; count[i] = (float)s_n[b]; }
        }
    }
    return 0;
}

/* A separable blur of N planes (H, W) by the taps k[0..2r] (k[r] the centre), edges replicated: along each
   row into tmp, then along each column into out, each sum taken from the first tap to the last (the order
   of refine.smooth_silhouette's two convolutions). For the gradient refinement's smoothed silhouette, which
   torch's CPU conv2d of one channel computes about ten times slower. */
int mocap_blur_separable(const float *in, float *tmp, float *out, int N, int H, int W, const float *k, int r, int threads) {
    if (r < 0 || H <= 0 || W <= 0) return -1;
#pragma omp parallel num_threads(threads)
    {
        float pad[W + 2 * r];
#pragma omp for schedule(static)
        for (int64_t row = 0; row < (int64_t)N * H; ++row) {
            const float *src = in + row * W;
            float *dst = tmp + row * W;
            for (int j = 0; j < r; ++j) { pad[j] = src[0]; pad[W + r + j] = src[W - 1]; }
            for (int x = 0; x < W; ++x) pad[r + x] = src[x];
            for (int x = 0; x < W; ++x) dst[x] = 0.0f;
            for (int i = 0; i <= 2 * r; ++i) {
                const float ki = k[i];
                const float *p = pad + i;
                for (int x = 0; x < W; ++x) dst[x] += ki * p[x];
            }
        }
    }
#pragma omp parallel for num_threads(threads) schedule(static)
    for (int64_t row = 0; row < (int64_t)N * H; ++row) {
        const int64_t n = row / H;
        const int y = (int)(row % H);
        const float *plane = tmp + n * (int64_t)H * W;
        float *dst = out + row * W;
        for (int x = 0; x < W; ++x) dst[x] = 0.0f;
        for (int i = 0; i <= 2 * r; ++i) {
            int j = y + i - r;
            j = j < 0 ? 0 : (j >= H ? H - 1 : j);
            const float *src = plane + (int64_t)j * W;
            const float ki = k[i];
            for (int x = 0; x < W; ++x) dst[x] += ki * src[x];
        }
    }
    return 0;
}

/* The exact squared Euclidean distance to the nearest edge pixel of N planes (H, W), up to T, as
   mocap_torch.observe.distance.squared_distance_truncated computes it: a row pass (the L1 distance
   along the row, capped at T + 1, by a sweep each way), then a column pass (the minimum over
   |k| <= min(T, H - 1) of the row pass squared plus k^2). Where the distance exceeds T the value is
   (T + 1)^2 or below (T + 1)^2 + T^2, as there. Only the box around each plane's edge pixels widened by
   T is computed (outside it every pixel is farther than T: (T + 1)^2). Integers throughout: the same
   values as the tensor path, exactly. */
int mocap_sq_distance_truncated(const uint8_t *edges, int32_t *out, int N, int H, int W, int T, int threads) {
    if (T < 0 || H <= 0 || W <= 0) return -1;
    const int32_t big = T + 1, big2 = (T + 1) * (T + 1);
    const int K = T < H - 1 ? T : H - 1;
#pragma omp parallel for num_threads(threads) schedule(static)
    for (int n = 0; n < N; ++n) {
        const uint8_t *e = edges + (int64_t)n * H * W;
        int32_t *o = out + (int64_t)n * H * W;
        int y0 = H, y1 = -1, x0 = W, x1 = -1;
        for (int y = 0; y < H; ++y)
            for (int x = 0; x < W; ++x)
                if (e[(int64_t)y * W + x]) {
                    if (y < y0) y0 = y;
                    if (y > y1) y1 = y;
                    if (x < x0) x0 = x;
                    if (x > x1) x1 = x;
                }
        for (int64_t i = 0; i < (int64_t)H * W; ++i) o[i] = big2;
        if (y1 < 0) continue; /* no edge pixel */
        const int ya = y0 - T < 0 ? 0 : y0 - T, yb = y1 + T >= H ? H - 1 : y1 + T;
        const int xa = x0 - T < 0 ? 0 : x0 - T, xb = x1 + T >= W ? W - 1 : x1 + T;
        const int w = xb - xa + 1, h = yb - ya + 1;
        int32_t *g2 = (int32_t *)malloc(sizeof(int32_t) * (size_t)w * (size_t)h);
        if (!g2) continue;
        for (int y = ya; y <= yb; ++y) { /* the row pass, squared */
            const uint8_t *er = e + (int64_t)y * W;
            int32_t *gr = g2 + (int64_t)(y - ya) * w;
            int32_t d = big;
            for (int x = xa; x <= xb; ++x) { d = er[x] ? 0 : (d + 1 < big ? d + 1 : big); gr[x - xa] = d; }
            d = big;
            for (int x = xb; x >= xa; --x) {
                d = er[x] ? 0 : (d + 1 < big ? d + 1 : big);
                if (d < gr[x - xa]) gr[x - xa] = d;
            }
            for (int x = 0; x < w; ++x) gr[x] *= gr[x];
        }
        for (int y = ya; y <= yb; ++y) { /* the column pass */
            int32_t *orow = o + (int64_t)y * W + xa;
            const int32_t *grow = g2 + (int64_t)(y - ya) * w;
            for (int x = 0; x < w; ++x) orow[x] = grow[x];
            for (int k = 1; k <= K; ++k) {
                const int32_t k2 = k * k;
                if (y - k >= ya) {
                    const int32_t *s = g2 + (int64_t)(y - k - ya) * w;
                    for (int x = 0; x < w; ++x) { const int32_t v = s[x] + k2; orow[x] = v < orow[x] ? v : orow[x]; }
                }
                if (y + k <= yb) {
                    const int32_t *s = g2 + (int64_t)(y + k - ya) * w;
                    for (int x = 0; x < w; ++x) { const int32_t v = s[x] + k2; orow[x] = v < orow[x] ? v : orow[x]; }
                }
            }
        }
        free(g2);
    }
    return 0;
}

/* The k x k block means of an 8-bit image (H, W, C) as float32 (H/k, W/k, C) in [0, 1], in the operations and
   order of mocap_torch.capture.png._shrink (each value over 255, the sums along the row, then down the column,
   then times 1 / k^2), so that the result is the same to the bit. */
int mocap_block_mean_u8(const uint8_t *in, float *out, int H, int W, int C, int k) {
    if (k < 1 || H < k || W < k || C < 1) return -1;
    const int h = H / k, w = W / k;
    const float inv = (float)(1.0 / (double)(k * k));
    float lut[256]; /* each value over 255, divided once */
    for (int i = 0; i < 256; ++i) lut[i] = (float)i / 255.0f;
    float *row = (float *)malloc(sizeof(float) * (size_t)w * (size_t)C);
    if (!row) return -2;
    for (int y = 0; y < h; ++y) {
        float *o = out + (int64_t)y * w * C;
        for (int i = 0; i < k; ++i) {
            const uint8_t *src = in + ((int64_t)y * k + i) * W * C;
            for (int x = 0; x < w; ++x) {
                const uint8_t *px = src + (int64_t)x * k * C;
                for (int c = 0; c < C; ++c) {
                    float a = lut[px[c]];
                    for (int j = 1; j < k; ++j) a = a + lut[px[j * C + c]];
                    row[x * C + c] = i == 0 ? a : row[x * C + c] + a;
                }
            }
        }
        for (int x = 0; x < w * C; ++x) o[x] = row[x] * inv;
    }
    free(row);
    return 0;
}

/* ---- PNG rows unfiltered (mocap_torch.capture.png): the inflated image data of an 8-bit, non-interlaced
   PNG, H rows of one filter-type byte and rowbytes bytes, to H * rowbytes pixel bytes, bpp bytes a pixel.
   The five filters of the PNG specification (section 9); the first row's previous row is zeros. Paeth, the
   filter most rows of camera frames take, runs along the row one pixel after the other: for three bytes a
   pixel (RGB) its three channels go in one small vector, without branches (a third of the scalar loop's
   time here). Exact integer arithmetic: the pixels libspng and Pillow decode. Returns 0, or -1 - y for an
   unknown filter type in row y. */
static inline int iabs_(int x) { return x < 0 ? -x : x; }

static inline int paeth_(int a, int b, int c) {
    const int pa = iabs_(b - c), pb = iabs_(a - c), pc = iabs_(a + b - 2 * c);
    const int bc = pc < pb ? c : b, pbc = pc < pb ? pc : pb;
    return pbc < pa ? bc : a;
}

static void paeth_rgb_(const uint8_t *restrict s, const uint8_t *restrict prev, uint8_t *restrict o, int rowbytes) {
    typedef int16_t v4 __attribute__((vector_size(8)));
    typedef uint8_t b4 __attribute__((vector_size(4)));
#define LOAD3(p) __builtin_convertvector(((b4){(p)[0], (p)[1], (p)[2], 0}), v4)
    v4 c = LOAD3(prev);
    v4 a = (LOAD3(s) + c) & 255;
    o[0] = (uint8_t)a[0], o[1] = (uint8_t)a[1], o[2] = (uint8_t)a[2];
    for (int i = 3; i + 3 <= rowbytes; i += 3) {
        const v4 b = LOAD3(prev + i), x = LOAD3(s + i);
        const v4 bc = b - c, d = a - c, e = d + bc;        /* p - a, p - b, p - c of p = a + b - c */
        const v4 sa = bc >> 15, sb = d >> 15, se = e >> 15;
        const v4 pa = (bc ^ sa) - sa, pb = (d ^ sb) - sb, pc = (e ^ se) - se;
        const v4 cb = pc < pb;                             /* c nearer than b (ties to b) */
        const v4 near = (c & cb) | (b & ~cb), pn = (pc & cb) | (pb & ~cb);
        const v4 na = pn < pa;                             /* b or c nearer than a (ties to a) */
        a = (x + ((near & na) | (a & ~na))) & 255;
        o[i] = (uint8_t)a[0], o[i + 1] = (uint8_t)a[1], o[i + 2] = (uint8_t)a[2];
        c = b;
    }
#undef LOAD3
}

int mocap_png_unfilter(const uint8_t *in, uint8_t *out, int H, int rowbytes, int bpp) {
    if (H < 1 || rowbytes < 1 || bpp < 1 || bpp > 8 || rowbytes % bpp) return -(H + 2);
    const uint8_t *prev = NULL;
    for (int y = 0; y < H; ++y) {
        const uint8_t *restrict s = in + (int64_t)y * (rowbytes + 1) + 1;
        uint8_t *restrict o = out + (int64_t)y * rowbytes;
        const int f = s[-1];
        if (f == 0 || (f == 2 && !prev)) {
            memcpy(o, s, (size_t)rowbytes);
        } else if (f == 1 || (f == 4 && !prev)) {          /* Paeth over a zero row is Sub */
            for (int i = 0; i < bpp; ++i) o[i] = s[i];
            for (int i = bpp; i < rowbytes; ++i) o[i] = (uint8_t)(s[i] + o[i - bpp]);
        } else if (f == 2) {
            for (int i = 0; i < rowbytes; ++i) o[i] = (uint8_t)(s[i] + prev[i]);
        } else if (f == 3) {
            for (int i = 0; i < bpp; ++i) o[i] = (uint8_t)(s[i] + (prev ? prev[i] >> 1 : 0));
            for (int i = bpp; i < rowbytes; ++i) o[i] = (uint8_t)(s[i] + ((o[i - bpp] + (prev ? prev[i] : 0)) >> 1));
        } else if (f == 4 && bpp == 3) {
            paeth_rgb_(s, prev, o, rowbytes);
        } else if (f == 4) {
            for (int i = 0; i < bpp; ++i) o[i] = (uint8_t)(s[i] + prev[i]);
            for (int i = bpp; i < rowbytes; ++i) o[i] = (uint8_t)(s[i] + paeth_(o[i - bpp], prev[i], prev[i - bpp]));
        } else {
            return -1 - y;
        }
        prev = o;
    }
    return 0;
}

/* ---- the observation stage's silhouettes and edges (mocap_torch.observe), per camera plane (H, W)

   Binary morphology with a (2r + 1) square, pixels outside the image neutral (they never dilate into it and
   never erode it), as observe.morphology._morph: along each row, then down each column. Exact (booleans). */
static void morph_rows(const uint8_t *restrict in, uint8_t *restrict out, int H, int W, int r, int dilation) {
    for (int y = 0; y < H; ++y) {
        const uint8_t *restrict s = in + (int64_t)y * W;
        uint8_t *restrict o = out + (int64_t)y * W;
        for (int x = 0; x < W; ++x) o[x] = s[x];
        for (int k = 1; k <= r && k < W; ++k) {
            if (dilation) {
                for (int x = 0; x < W - k; ++x) o[x] |= s[x + k];
                for (int x = k; x < W; ++x) o[x] |= s[x - k];
            } else {
                for (int x = 0; x < W - k; ++x) o[x] &= s[x + k];
                for (int x = k; x < W; ++x) o[x] &= s[x - k];
            }
        }
    }
}

static void morph_cols(const uint8_t *restrict in, uint8_t *restrict out, int H, int W, int r, int dilation) {
    for (int y = 0; y < H; ++y) {
        uint8_t *restrict o = out + (int64_t)y * W;
        const uint8_t *restrict s = in + (int64_t)y * W;
        for (int x = 0; x < W; ++x) o[x] = s[x];
        for (int k = -r; k <= r; ++k) {
            const int j = y + k;
            if (k == 0 || j < 0 || j >= H) continue;
            const uint8_t *restrict t = in + (int64_t)j * W;
            if (dilation)
                for (int x = 0; x < W; ++x) o[x] |= t[x];
            else
                for (int x = 0; x < W; ++x) o[x] &= t[x];
        }
    }
}

/* in -> out by a (2r + 1) square, through tmp (a plane of scratch, neither in nor out); in and out may be the same plane. */
static void morph(const uint8_t *in, uint8_t *out, uint8_t *tmp, int H, int W, int r, int dilation) {
    if (r <= 0) {
        if (out != in)
            for (int64_t i = 0; i < (int64_t)H * W; ++i) out[i] = in[i];
        return;
    }
    morph_rows(in, tmp, H, W, r, dilation);
    morph_cols(tmp, out, H, W, r, dilation);
}

/* A thread's scratch, kept from call to call (a fresh allocation of a few planes each call costs its page faults). */
static void *scratch(size_t bytes) {
    static _Thread_local void *buf = NULL;
    static _Thread_local size_t have = 0;
    if (bytes > have) {
        free(buf);
        buf = malloc(bytes);
        have = buf ? bytes : 0;
    }
    return buf;
}

/* The plate's shadows of observe.background._foreground ("shadow"): a foreground pixel that looks like the
   plate darkened is background. Grey (C 1): alpha = I / max(B, 1e-6) within [lo, hi]. RGB: alpha = (I . B) /
   max(B . B, 1e-6) within [lo, hi], and the chromaticity distortion |I - alpha B|^2 <= c2 alpha alpha (B . B)
   (c2 the squared chroma threshold). Each operation in the tensor path's order and rounding (the dot products
   summed in channel order, alpha B then subtracted, c2 alpha then times alpha then times B . B), so that the
   same pixels are shadow. */
static inline int shadow_px(const float *restrict x, const float *restrict p, int64_t HW, int64_t i, int C, float lo, float hi, float c2) {
    if (C == 1) {
        const float alpha = x[i] / (p[i] > 1e-6f ? p[i] : 1e-6f);
        return alpha >= lo && alpha <= hi;
    }
    const float x0 = x[i], x1 = x[HW + i], x2 = x[2 * HW + i], b0 = p[i], b1 = p[HW + i], b2 = p[2 * HW + i];
    const float bb = (b0 * b0 + b1 * b1) + b2 * b2;
    const float alpha = ((x0 * b0 + x1 * b1) + x2 * b2) / (bb > 1e-6f ? bb : 1e-6f);
    const float r0 = x0 - alpha * b0, r1 = x1 - alpha * b1, r2 = x2 - alpha * b2;
    const float cd2 = (r0 * r0 + r1 * r1) + r2 * r2;
    return alpha >= lo && alpha <= hi && cd2 <= ((c2 * alpha) * alpha) * bb;
}

/* The silhouettes from a background plate, observe.background._foreground ("difference", or with shadow set
   "shadow": shadow_px) then observe.morphology._clean: foreground where max_c |I_c - B_c| > thr (float32, as
   torch compares), then an erosion by a k square, a dilation by a (2k - 1) square and an erosion by a k square
   (k = 2r + 1). img, bg (N, C, H, W) float32 (C 3 for the shadows' colour test, or 1); out (N, H, W) 0/1. The
   same booleans as the tensor path. */
int mocap_plate_silhouette(const float *img, const float *bg, uint8_t *out, int N, int C, int H, int W, float thr, int r, int threads,
                           int shadow, float lo, float hi, float c2) {
    if (H <= 0 || W <= 0 || C < 1 || r < 0 || (shadow && C != 1 && C != 3)) return -1;
    const int64_t HW = (int64_t)H * W;
    int fail = 0;
#pragma omp parallel for num_threads(threads) schedule(static) reduction(| : fail)
    for (int n = 0; n < N; ++n) {
        uint8_t *restrict o = out + n * HW;
        uint8_t *a = (uint8_t *)scratch((size_t)(2 * HW));
        if (!a) { fail |= 1; continue; }
        uint8_t *b = a + HW;
        const float *restrict x = img + (int64_t)n * C * HW, *restrict p = bg + (int64_t)n * C * HW;
        if (C == 3) {
            for (int64_t i = 0; i < HW; ++i) {
                const float d0 = fabsf(x[i] - p[i]), d1 = fabsf(x[HW + i] - p[HW + i]), d2 = fabsf(x[2 * HW + i] - p[2 * HW + i]);
                const float d01 = d1 > d0 ? d1 : d0;
                o[i] = (d2 > d01 ? d2 : d01) > thr;
            }
        } else {
            for (int64_t i = 0; i < HW; ++i) {
                float d = fabsf(x[i] - p[i]);
                for (int c = 1; c < C; ++c) {
                    const float e = fabsf(x[c * HW + i] - p[c * HW + i]);
                    d = e > d ? e : d;
                }
                o[i] = d > thr;
            }
        }
        if (shadow)
            for (int64_t i = 0; i < HW; ++i)
                if (o[i] && shadow_px(x, p, HW, i, C, lo, hi, c2)) o[i] = 0;
        morph(o, a, b, H, W, r, 0);
        morph(a, a, b, H, W, 2 * r, 1);
        morph(a, o, b, H, W, r, 0);
    }
    return fail ? -2 : 0;
}

/* One row of the unnormalised Sobel gradient from three rows of the padded grey image (rm, r0, rp: the rows
   above, at and below, each from its first pixel, a valid pixel before it and after its last), and its
   squared magnitude. */
static void sobel_row(const float *restrict rm, const float *restrict r0, const float *restrict rp, float *restrict ox, float *restrict oy,
                      float *restrict om, int W) {
    for (int i = 0; i < W; ++i) {
        const float vx = ((rm[i + 1] - rm[i - 1]) + (rp[i + 1] - rp[i - 1])) + 2.0f * (r0[i + 1] - r0[i - 1]);
        const float vy = ((rp[i - 1] + rp[i + 1]) + 2.0f * rp[i]) - ((rm[i - 1] + rm[i + 1]) + 2.0f * rm[i]);
        ox[i] = vx;
        oy[i] = vy;
        om[i] = fmaf(vy, vy, vx * vx);
    }
}

/* Sobel edges near the silhouette, observe.edges._edges (method "sobel", edges "near_silhouette"): the grey
   image (Rec. 601 weights, summed in channel order), the unnormalised Sobel gradient with the border
   replicated, its squared magnitude (gx * gx, then gy * gy added by a fused multiply-add, as torch's
   vectorised addcmul_ does), kept where it is above t2 and a ridge along the dominant axis (strictly above
   the neighbour before, above (1 - 1e-6) times the one after: hair; the magnitude 0 outside the image); the
   edges kept within the silhouette dilated by a (2 band + 1) square, and the silhouette's inner boundary (its
   pixels with a 4-neighbour outside it, the image border not outside) added. img (N, C, H, W) float32, C 1
   or 3; sil, out (N, H, W) 0/1. The same booleans as the tensor path, on the whole image (the tensor path's
   box around the silhouette gives the same edges). */
int mocap_sobel_near(const float *img, const uint8_t *sil, uint8_t *out, int N, int C, int H, int W, float t2, float hair, int band, int threads) {
    if (H <= 0 || W <= 0 || (C != 1 && C != 3) || band < 0) return -1;
    const int64_t HW = (int64_t)H * W;
    const int64_t WP = W + 2, HWP = (int64_t)(H + 2) * WP; /* planes padded by one pixel each side */
    const float w0 = 0.299f, w1 = 0.587f, w2 = 0.114f;
    int fail = 0;
#pragma omp parallel for num_threads(threads) schedule(static) reduction(| : fail)
    for (int n = 0; n < N; ++n) {
        float *g = (float *)scratch(sizeof(float) * (size_t)(2 * HWP + 2 * HW) + (size_t)(2 * HW));
        if (!g) { fail |= 1; continue; }
        float *mag = g + HWP, *gx = g + 2 * HWP, *gy = gx + HW;
        uint8_t *dil = (uint8_t *)(gy + HW), *tmp = dil + HW;
        const float *restrict x = img + (int64_t)n * C * HW;
        const uint8_t *restrict s = sil + n * HW;
        uint8_t *restrict o = out + n * HW;
        for (int y = 0; y < H; ++y) { /* grey, its border replicated */
            float *restrict gr = g + (int64_t)(y + 1) * WP + 1;
            const float *restrict r = x + (int64_t)y * W;
            if (C == 1)
                for (int i = 0; i < W; ++i) gr[i] = r[i];
            else
                for (int i = 0; i < W; ++i) gr[i] = (r[i] * w0 + r[HW + i] * w1) + r[2 * HW + i] * w2;
            gr[-1] = gr[0];
            gr[W] = gr[W - 1];
        }
        for (int i = 0; i < WP; ++i) {
            g[i] = g[WP + i];
            g[(int64_t)(H + 1) * WP + i] = g[(int64_t)H * WP + i];
        }
        for (int i = 0; i < WP; ++i) mag[i] = mag[(int64_t)(H + 1) * WP + i] = 0.0f;
        for (int y = 0; y < H; ++y) {
            const float *restrict rm = g + (int64_t)y * WP + 1, *restrict r0 = rm + WP, *restrict rp = r0 + WP;
            float *restrict ox = gx + (int64_t)y * W, *restrict oy = gy + (int64_t)y * W, *restrict om = mag + (int64_t)(y + 1) * WP + 1;
            sobel_row(rm, r0, rp, ox, oy, om, W);
            om[-1] = om[W] = 0.0f;
        }
        morph(s, dil, tmp, H, W, band, 1);
        for (int y = 0; y < H; ++y) {
            const float *restrict m0 = mag + (int64_t)(y + 1) * WP + 1, *restrict mu = m0 - WP, *restrict md = m0 + WP;
            const float *restrict ox = gx + (int64_t)y * W, *restrict oy = gy + (int64_t)y * W;
            const uint8_t *restrict dr = dil + (int64_t)y * W;
            uint8_t *restrict orow = o + (int64_t)y * W;
            for (int i = 0; i < W; ++i) {
                const float c = m0[i], left = m0[i - 1], right = m0[i + 1] * hair, up = mu[i], down = md[i] * hair;
                float nx = left > right ? left : right, ny = up > down ? up : down;
                nx = nx > t2 ? nx : t2;
                ny = ny > t2 ? ny : t2;
                const int keep = fabsf(ox[i]) >= fabsf(oy[i]) ? c > nx : c > ny;
                orow[i] = (uint8_t)(keep & dr[i]);
            }
        }
        for (int y = 0; y < H; ++y) { /* the inner boundary: a 4-neighbour in the image and outside the silhouette */
            const uint8_t *restrict sr = s + (int64_t)y * W, *restrict su = y > 0 ? sr - W : sr, *restrict sd = y < H - 1 ? sr + W : sr;
            uint8_t *restrict orow = o + (int64_t)y * W;
            orow[0] |= sr[0] & !(su[0] & sd[0] & (W > 1 ? sr[1] : 1));
            for (int i = 1; i < W - 1; ++i) orow[i] |= sr[i] & !(su[i] & sd[i] & sr[i - 1] & sr[i + 1]);
            if (W > 1) orow[W - 1] |= sr[W - 1] & !(su[W - 1] & sd[W - 1] & sr[W - 2]);
        }
    }
    return fail ? -2 : 0;
}

/* ---- the poses' capsules: forward kinematics and projection (Likelihood's "kinematics" and "projection" stages)

   Per tile of B particles (the lanes, innermost): every link frame composed with its parent's (frames in
   depth-first order, parents first), then each part's two axis end points put into the world and projected
   into every camera with OpenCV's radial-tangential distortion, as mocap_torch.cameras.Cameras.project and
   mocap_torch.render.raster.project_parts do. A revolute frame's local rotation is A0 + sin(q) A1 +
   (1 - cos(q)) A2, with A0 its offset rotation and A1, A2 that times the axis' cross-product matrix and its
   square (Rodrigues' formula, multiplied out once in double by the caller); the cosines and sines of the
   poses come from the caller, (D, stride) like the poses, stride >= P a multiple of B (the lanes past the
   last particle are computed, not written). The order of the operations is not the tensor path's:
   the results agree with it to float32 rounding, not to the bit.

   kind: 0 fixed, 1 revolute, 2 prismatic (moving along pdir, its axis in the parent frame); dof: the pose
   index of each frame's joint (-1: fixed). cam (V, 23): R (9, world -> camera), t (3), fx, skew, cx, fy, cy,
   k1, k2, p1, p2, k3, (fx + fy) / 2. Writes caps (8, V, L, P): ax, ay, bx, by, r0, r1, z0, z1, and valid
   (V, L, P): both ends deeper than min_depth; and where joints is not NULL, joints (P, J, 3): each marker point
   (J, 3) in its link's world frame, as BodyModel.joints. caps NULL: the joints alone. Returns 0, or -1 if there
   are too many frames. */
#define MAX_FRAMES 64
#define CAM_FIELDS 23

int mocap_pose_capsules(const float *q, const float *cosq, const float *sinq, int P, int stride, int F, const int *parent,
                        const int *kind, const int *dof, const float *A, const float *off_t, const float *pdir,
                        int L, const int *part_link, const float *pts, const float *radii, int V, const float *cam,
                        float min_depth, int J, const int *marker_link, const float *markers, int threads,
                        float *caps, uint8_t *valid, float *joints) {
    if (F > MAX_FRAMES) return -1;
    const int tiles = (P + B - 1) / B;
    const int64_t VLP = (int64_t)V * L * P;
#pragma omp parallel for num_threads(threads) schedule(static)
    for (int tile = 0; tile < tiles; ++tile) {
        const int p0 = tile * B, nb = P - p0 < B ? P - p0 : B;
        float R[MAX_FRAMES][9][B], t[MAX_FRAMES][3][B];
        for (int f = 0; f < F; ++f) {
            float Rl[9][B], tl[3][B];
            const float *a0 = A + f * 27, *a1 = a0 + 9, *a2 = a0 + 18;
            const int d = dof[f];
            if (kind[f] == 1) {
                const float *c = cosq + (int64_t)d * stride + p0, *s = sinq + (int64_t)d * stride + p0;
                for (int k = 0; k < 9; ++k)
#pragma omp simd
                    for (int i = 0; i < B; ++i) Rl[k][i] = a0[k] + s[i] * a1[k] + (1.0f - c[i]) * a2[k];
            } else {
                for (int k = 0; k < 9; ++k)
#pragma omp simd
                    for (int i = 0; i < B; ++i) Rl[k][i] = a0[k];
            }
            for (int k = 0; k < 3; ++k) {
                const float o = off_t[f * 3 + k];
                if (kind[f] == 2) {
                    const float *x = q + (int64_t)d * stride + p0, dir = pdir[f * 3 + k];
#pragma omp simd
                    for (int i = 0; i < B; ++i) tl[k][i] = o + dir * x[i];
                } else {
#pragma omp simd
                    for (int i = 0; i < B; ++i) tl[k][i] = o;
                }
            }
            const int pa = parent[f];
            if (pa < 0) {
                for (int k = 0; k < 9; ++k)
                    for (int i = 0; i < B; ++i) R[f][k][i] = Rl[k][i];
                for (int k = 0; k < 3; ++k)
                    for (int i = 0; i < B; ++i) t[f][k][i] = tl[k][i];
                continue;
            }
            for (int r = 0; r < 3; ++r) {
                for (int c = 0; c < 3; ++c)
#pragma omp simd
                    for (int i = 0; i < B; ++i)
                        R[f][r * 3 + c][i] = R[pa][r * 3][i] * Rl[c][i] + R[pa][r * 3 + 1][i] * Rl[3 + c][i] + R[pa][r * 3 + 2][i] * Rl[6 + c][i];
#pragma omp simd
                for (int i = 0; i < B; ++i)
                    t[f][r][i] = t[pa][r][i] + (R[pa][r * 3][i] * tl[0][i] + R[pa][r * 3 + 1][i] * tl[1][i] + R[pa][r * 3 + 2][i] * tl[2][i]);
            }
        }
        for (int j = 0; joints && j < J; ++j) {
            const int f = marker_link[j];
            const float *m = markers + j * 3;
            for (int r = 0; r < 3; ++r) {
                float x[B];
#pragma omp simd
                for (int i = 0; i < B; ++i) x[i] = (R[f][r * 3][i] * m[0] + R[f][r * 3 + 1][i] * m[1] + R[f][r * 3 + 2][i] * m[2]) + t[f][r][i];
                for (int i = 0; i < nb; ++i) joints[((int64_t)(p0 + i) * J + j) * 3 + r] = x[i];
            }
        }
        for (int l = 0; caps && l < L; ++l) {
            const int f = part_link[l];
            float X[2][3][B];
            for (int e = 0; e < 2; ++e) {
                const float *pt = pts + (l * 2 + e) * 3;
                for (int r = 0; r < 3; ++r)
#pragma omp simd
                    for (int i = 0; i < B; ++i)
                        X[e][r][i] = (R[f][r * 3][i] * pt[0] + R[f][r * 3 + 1][i] * pt[1] + R[f][r * 3 + 2][i] * pt[2]) + t[f][r][i];
            }
            for (int v = 0; v < V; ++v) {
                const float *cv = cam + v * CAM_FIELDS;
                const float fx = cv[12], sk = cv[13], cx = cv[14], fy = cv[15], cy = cv[16];
                const float k1 = cv[17], k2 = cv[18], p1 = cv[19], p2 = cv[20], k3 = cv[21], fm = cv[22];
                float u[2][B], w[2][B], rad[2][B], z[2][B];
                for (int e = 0; e < 2; ++e) {
                    const float re = radii[l * 2 + e] * fm;
#pragma omp simd
                    for (int i = 0; i < B; ++i) {
                        const float xc = cv[0] * X[e][0][i] + cv[1] * X[e][1][i] + cv[2] * X[e][2][i] + cv[9];
                        const float yc = cv[3] * X[e][0][i] + cv[4] * X[e][1][i] + cv[5] * X[e][2][i] + cv[10];
                        const float zc = cv[6] * X[e][0][i] + cv[7] * X[e][1][i] + cv[8] * X[e][2][i] + cv[11];
                        const float zz = zc > min_depth ? zc : min_depth;
                        const float x = xc / zz, y = yc / zz, r2 = x * x + y * y;
                        const float radial = 1.0f + r2 * (k1 + r2 * (k2 + r2 * k3));
                        const float xd = x * radial + 2.0f * p1 * x * y + p2 * (r2 + 2.0f * x * x);
                        const float yd = y * radial + p1 * (r2 + 2.0f * y * y) + 2.0f * p2 * x * y;
                        u[e][i] = fx * xd + sk * yd + cx;
                        w[e][i] = fy * yd + cy;
                        rad[e][i] = re / zz;
                        z[e][i] = zc;
                    }
                }
                const int64_t o = ((int64_t)v * L + l) * P + p0;
                for (int i = 0; i < nb; ++i) {
                    caps[o + i] = u[0][i];
                    caps[VLP + o + i] = w[0][i];
                    caps[2 * VLP + o + i] = u[1][i];
                    caps[3 * VLP + o + i] = w[1][i];
                    caps[4 * VLP + o + i] = rad[0][i];
                    caps[5 * VLP + o + i] = rad[1][i];
                    caps[6 * VLP + o + i] = z[0][i];
                    caps[7 * VLP + o + i] = z[1][i];
                    valid[o + i] = (uint8_t)(z[0][i] > min_depth && z[1][i] > min_depth);
                }
            }
        }
    }
    return 0;
}

/* BodyModel.reach, per pose: the revolute degrees of freedom dofs (k of them, of one chain, root first) of the
   poses q (N, D, in place) moved so that the marker point (3, in the chain's last link) comes near target (N, 3).
   With k >= 2 the last (the knee) is first bent to the target's distance from the first's joint (the law of
   cosines; knee_sign the side of its limits), then `iterations` damped least squares steps (damping lambda),
   each at most 0.5 rad a degree of freedom, the Jacobian's columns the world axes crossed with the lever to
   the marker; after each change the moved degrees of freedom are clamped to [lower, upper]. chain (n_chain):
   the frames from the root to the marker's link; slot (k): each dof's place in it. The frames' tables are
   mocap_pose_capsules' (A, off_t, pdir, kind, dof) and axes (F, 3) each joint's axis in its frame. In double,
   and in another order than the tensor path: the poses agree with it to rounding, not to the bit. */
static void chain_frames(const float *qp, int n_chain, const int *chain, const int *kind, const int *dof, const float *A,
                         const float *off_t, const float *pdir, double R[][9], double t[][3]) {
    for (int c = 0; c < n_chain; ++c) {
        const int f = chain[c];
        const float *a0 = A + f * 27, *a1 = a0 + 9, *a2 = a0 + 18;
        double Rl[9], tl[3];
        if (kind[f] == 1) {
            const double s = sin((double)qp[dof[f]]), cm = 1.0 - cos((double)qp[dof[f]]);
            for (int e = 0; e < 9; ++e) Rl[e] = (double)a0[e] + s * a1[e] + cm * a2[e];
        } else {
            for (int e = 0; e < 9; ++e) Rl[e] = a0[e];
        }
        for (int e = 0; e < 3; ++e) tl[e] = (double)off_t[f * 3 + e] + (kind[f] == 2 ? (double)pdir[f * 3 + e] * qp[dof[f]] : 0.0);
        if (c == 0) {
            for (int e = 0; e < 9; ++e) R[0][e] = Rl[e];
            for (int e = 0; e < 3; ++e) t[0][e] = tl[e];
            continue;
        }
        const double *P = R[c - 1];
        for (int r = 0; r < 3; ++r) {
            for (int cc = 0; cc < 3; ++cc) R[c][r * 3 + cc] = P[r * 3] * Rl[cc] + P[r * 3 + 1] * Rl[3 + cc] + P[r * 3 + 2] * Rl[6 + cc];
            t[c][r] = t[c - 1][r] + P[r * 3] * tl[0] + P[r * 3 + 1] * tl[1] + P[r * 3 + 2] * tl[2];
        }
    }
}

static void marker_point(const double *R, const double *t, const float *m, double *p) {
    for (int r = 0; r < 3; ++r) p[r] = R[r * 3] * m[0] + R[r * 3 + 1] * m[1] + R[r * 3 + 2] * m[2] + t[r];
}

int mocap_reach(float *q, int N, int D, const float *target, const int *kind, const int *dof, const float *A, const float *off_t,
                const float *pdir, const float *axes, int n_chain, const int *chain, const float *marker, int k, const int *dofs,
                const int *slot, const float *lower, const float *upper, int knee_sign, int iterations, float damping, int threads) {
    if (n_chain > MAX_FRAMES || k < 1 || k > 3) return -1;
#pragma omp parallel for num_threads(threads) schedule(static)
    for (int n = 0; n < N; ++n) {
        float *qp = q + (int64_t)n * D;
        const float *g = target + (int64_t)n * 3;
        double R[MAX_FRAMES][9], t[MAX_FRAMES][3], p[3];
        const int last = n_chain - 1;
        if (k >= 2) { /* the knee bent to the target's distance */
            chain_frames(qp, n_chain, chain, kind, dof, A, off_t, pdir, R, t);
            marker_point(R[last], t[last], marker, p);
            const double *hip = t[slot[0]], *knee = t[slot[k - 1]];
            double l1 = 0, l2 = 0, d = 0;
            for (int e = 0; e < 3; ++e) {
                l1 += (knee[e] - hip[e]) * (knee[e] - hip[e]);
                l2 += (p[e] - knee[e]) * (p[e] - knee[e]);
                d += ((double)g[e] - hip[e]) * ((double)g[e] - hip[e]);
            }
            l1 = sqrt(l1), l2 = sqrt(l2), d = sqrt(d);
            const double lo = fabs(l1 - l2) + 1e-3, hi = l1 + l2 - 1e-3;
            d = d < lo ? lo : d;
            d = d > hi ? hi : d;
            double c = (d * d - l1 * l1 - l2 * l2) / (2.0 * l1 * l2);
            c = c < -1.0 ? -1.0 : (c > 1.0 ? 1.0 : c);
            const int kn = dofs[k - 1];
            qp[kn] = clampf((float)(knee_sign * acos(c)), lower[kn], upper[kn]);
        }
        for (int it = 0; it < iterations; ++it) {
            chain_frames(qp, n_chain, chain, kind, dof, A, off_t, pdir, R, t);
            marker_point(R[last], t[last], marker, p);
            double J[3][3] = {{0}}, r[3];
            for (int j = 0; j < k; ++j) {
                const double *Rs = R[slot[j]], *ts = t[slot[j]];
                const float *a = axes + chain[slot[j]] * 3;
                double w[3], l[3];
                for (int e = 0; e < 3; ++e) {
                    w[e] = Rs[e * 3] * a[0] + Rs[e * 3 + 1] * a[1] + Rs[e * 3 + 2] * a[2];
                    l[e] = p[e] - ts[e];
                }
                J[0][j] = w[1] * l[2] - w[2] * l[1];
                J[1][j] = w[2] * l[0] - w[0] * l[2];
                J[2][j] = w[0] * l[1] - w[1] * l[0];
            }
            for (int e = 0; e < 3; ++e) r[e] = (double)g[e] - p[e];
            double M[3][3], x[3];
            for (int a = 0; a < 3; ++a)
                for (int b = 0; b < 3; ++b) {
                    double s = a == b ? (double)damping : 0.0;
                    for (int j = 0; j < k; ++j) s += J[a][j] * J[b][j];
                    M[a][b] = s;
                }
            /* M x = r by the adjugate (M is symmetric positive definite) */
            const double c00 = M[1][1] * M[2][2] - M[1][2] * M[2][1], c01 = M[1][2] * M[2][0] - M[1][0] * M[2][2],
                         c02 = M[1][0] * M[2][1] - M[1][1] * M[2][0];
            const double det = M[0][0] * c00 + M[0][1] * c01 + M[0][2] * c02;
            const double c10 = M[0][2] * M[2][1] - M[0][1] * M[2][2], c11 = M[0][0] * M[2][2] - M[0][2] * M[2][0],
                         c12 = M[0][1] * M[2][0] - M[0][0] * M[2][1];
            const double c20 = M[0][1] * M[1][2] - M[0][2] * M[1][1], c21 = M[0][2] * M[1][0] - M[0][0] * M[1][2],
                         c22 = M[0][0] * M[1][1] - M[0][1] * M[1][0];
            x[0] = (c00 * r[0] + c10 * r[1] + c20 * r[2]) / det;
            x[1] = (c01 * r[0] + c11 * r[1] + c21 * r[2]) / det;
            x[2] = (c02 * r[0] + c12 * r[1] + c22 * r[2]) / det;
            for (int j = 0; j < k; ++j) {
                double dq = J[0][j] * x[0] + J[1][j] * x[1] + J[2][j] * x[2];
                dq = dq < -0.5 ? -0.5 : (dq > 0.5 ? 0.5 : dq);
                const int dj = dofs[j];
                qp[dj] = clampf((float)(qp[dj] + dq), lower[dj], upper[dj]);
            }
        }
    }
    return 0;
}
