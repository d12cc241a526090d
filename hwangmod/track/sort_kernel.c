/* The compiled SORT frame of hwangmod.track.sort.Sort (hwangmod/track/kernel.py builds and calls it):
   predict, IoU, the one-candidate shortcut, Kalman update, births, output and reaping over the numpy
   path's packed state rows, in the same operations and order, so the tracks agree bit for bit.
   Boxes [x1, y1, x2, y2] px; translations camera frame mm. Build with -ffp-contract=off. */
#include <math.h>
#include <stdint.h>
#include <string.h>

/* Every layout constant comes from the compiler's command line (hwangmod/track/kernel.py, defines()):
   the state rows' columns and the filter constants from hwangmod/track/state.py, the ctl slots, flags and
   output width from kernel.py. Nothing here restates them (a missing one fails the build). */
#ifndef NC
#error "build through hwangmod.track.kernel, which passes the layout as -D flags"
#endif

static const double QA[4] = {Q_POS, Q_POS, Q_POS, Q_POS};
static const double QC[4] = {Q_VEL, Q_VEL, Q_SVEL, 0.0};
static const double RB[4] = {R_POS, R_POS, R_SHAPE, R_SHAPE};

static void state_box(const double *s, double *b) {
    double w = sqrt(s[2] * s[3]);
    double hw = w * 0.5, hh = (s[2] / w) * 0.5;
    b[0] = s[0] - hw; b[1] = s[1] - hh; b[2] = s[0] + hw; b[3] = s[1] + hh;
}

static void copy_track(double *st, int64_t *iv, int to, int from) {
    if (to != from) {
        memcpy(st + (size_t)to * NC, st + (size_t)from * NC, NC * sizeof(double));
        memcpy(iv + (size_t)to * NI, iv + (size_t)from * NI, NI * sizeof(int64_t));
    }
}

/* ctl: n nd phase k_lsa frame min_hits max_age next_id flags n_out; par: thr alpha beta tiny p0_pos p0_vel
   phase 0: predict, IoU, shortcut; returns NEED_LSA when the caller must run the Hungarian step on iou (nd x n)
   and call again with phase 1 and the assignment in asg (rows then cols); otherwise finishes the frame.
   out rows (OUT_COLS): x1 y1 x2 y2 id score class tx ty tz. */
int sort_step(double *st, int64_t *iv, const double *det, const double *score, const int64_t *cls,
              const double *tt, double *pred, double *iou, int64_t *asg, int64_t *work, double *out,
              int64_t *ctl, const double *par) {
    int n = (int)ctl[CTL_N], nd = (int)ctl[CTL_ND];
    double thr = par[0];
    int64_t *mt = work;            /* matched track per detection, -1 none, -2 dropped by the gate */
    int64_t *order = work + nd;    /* unmatched detections, in the order they become tracks */
    int nm = 0, nu = 0;
    if (ctl[CTL_PHASE] == 0) {
        int keep = 0;
        for (int i = 0; i < n; i++) {
            double *s = st + (size_t)i * NC;
            int64_t *v = iv + (size_t)i * NI;
            if (s[VEL + 2] + s[POS + 2] <= 0.0) s[VEL + 2] = 0.0;
            for (int q = 0; q < 4; q++) {
                double pa = s[PA + q], pb = s[PB + q], pc = s[PC + q];
                s[POS + q] = s[POS + q] + s[VEL + q];
                s[PA + q] = pa + 2.0 * pb + pc + QA[q];
                s[PB + q] = pb + pc;
                s[PC + q] = pc + QC[q];
            }
            for (int k = 0; k < 3; k++) s[T + k] = s[T + k] + s[TV + k];
            if (v[SINCE] > 0) v[STREAK] = 0;
            v[SINCE] += 1;
            double *b = pred + (size_t)keep * 4;
            state_box(s + POS, b);
            if (isnan(b[0]) || isnan(b[1]) || isnan(b[2]) || isnan(b[3])) continue;
            copy_track(st, iv, keep, i);
            keep++;
        }
        n = keep;
        ctl[CTL_N] = n;
        for (int d = 0; d < nd; d++) {
            const double *a = det + (size_t)d * 4;
            double area_a = (a[2] - a[0]) * (a[3] - a[1]);
            for (int t = 0; t < n; t++) {
                const double *b = pred + (size_t)t * 4;
                double xx1 = a[0] > b[0] ? a[0] : b[0], yy1 = a[1] > b[1] ? a[1] : b[1];
                double xx2 = a[2] < b[2] ? a[2] : b[2], yy2 = a[3] < b[3] ? a[3] : b[3];
                double w = xx2 - xx1, h = yy2 - yy1;
                w = w > 0.0 ? w : 0.0; h = h > 0.0 ? h : 0.0;  /* np.maximum(0, x): NaN stays NaN */
                if (isnan(xx2 - xx1)) w = NAN;
                if (isnan(yy2 - yy1)) h = NAN;
                double inter = w * h;
                double uni = area_a + (b[2] - b[0]) * (b[3] - b[1]) - inter;
                double den = (uni > par[3] || isnan(uni)) ? uni : par[3];
                iou[(size_t)d * n + t] = inter / den;
            }
        }
        for (int d = 0; d < nd; d++) mt[d] = -1;
        if (n > 0 && nd > 0) {
            int rmax = 0, cmax = 0;
            for (int d = 0; d < nd; d++) {
                int c = 0;
                for (int t = 0; t < n; t++) c += iou[(size_t)d * n + t] > thr;
                if (c > rmax) rmax = c;
            }
            for (int t = 0; t < n; t++) {
                int c = 0;
                for (int d = 0; d < nd; d++) c += iou[(size_t)d * n + t] > thr;
                if (c > cmax) cmax = c;
            }
            if (!(rmax == 1 && cmax == 1)) return NEED_LSA;
            for (int d = 0; d < nd; d++)
                for (int t = 0; t < n; t++)
                    if (iou[(size_t)d * n + t] > thr) mt[d] = t;
        }
        for (int d = 0; d < nd; d++) if (mt[d] < 0) order[nu++] = d;
    } else {
        int k = (int)ctl[CTL_K_LSA];
        for (int d = 0; d < nd; d++) mt[d] = -1;
        for (int j = 0; j < k; j++) {
            int64_t d = asg[j], t = asg[k + j];
            mt[d] = iou[(size_t)d * n + t] >= thr ? t : -2;
        }
        for (int d = 0; d < nd; d++) if (mt[d] == -1) order[nu++] = d;
        for (int j = 0; j < k; j++) if (mt[asg[j]] == -2) order[nu++] = asg[j];
    }
    int64_t flags = ctl[CTL_FLAGS];
    double alpha = par[1], beta = par[2];
    for (int d = 0; d < nd; d++) {
        if (mt[d] < 0) continue;
        nm++;
        double *s = st + (size_t)mt[d] * NC;
        int64_t *v = iv + (size_t)mt[d] * NI;
        const double *bx = det + (size_t)d * 4;
        double w = bx[2] - bx[0], h = bx[3] - bx[1];
        double z[4] = {bx[0] + w / 2.0, bx[1] + h / 2.0, w * h, w / h};
        for (int q = 0; q < 4; q++) {
            double a = s[PA + q], b = s[PB + q], c = s[PC + q];
            double S = a + RB[q];
            double k0 = a / S, k1 = b / S;
            double y = z[q] - s[POS + q];
            s[POS + q] = s[POS + q] + k0 * y;
            s[VEL + q] = s[VEL + q] + k1 * y;
            double m = 1.0 - k0, bk = b - k1 * a, kr = k0 * RB[q];
            double nc = (c - k1 * b) - k1 * bk + k1 * RB[q] * k1;
            s[PA + q] = m * a * m + kr * k0;
            s[PB + q] = m * bk + kr * k1;
            s[PC + q] = nc;
        }
        v[HITS] += 1; v[STREAK] += 1; v[SINCE] = 0;
        if (flags & FLAG_CLS) v[CLS] = cls[d];
        if (flags & FLAG_SCORE) s[SCORE] = score[d];
        if (flags & FLAG_T) {
            const double *nt = tt + (size_t)d * 3;
            for (int j = 0; j < 3; j++) {
                double r = nt[j] - s[T + j];
                if (v[HAS_T] == 0) { s[T + j] = nt[j]; s[TV + j] = 0.0; }
                else { s[T + j] = s[T + j] + alpha * r; s[TV + j] = s[TV + j] + beta * r; }
            }
            v[HAS_T] = 1;
        }
    }
    (void)nm;
    for (int j = 0; j < nu; j++) {
        int d = (int)order[j];
        double *s = st + (size_t)n * NC;
        int64_t *v = iv + (size_t)n * NI;
        const double *bx = det + (size_t)d * 4;
        memset(s, 0, NC * sizeof(double));
        memset(v, 0, NI * sizeof(int64_t));
        double w = bx[2] - bx[0], h = bx[3] - bx[1];
        s[POS] = bx[0] + w / 2.0; s[POS + 1] = bx[1] + h / 2.0; s[POS + 2] = w * h; s[POS + 3] = w / h;
        for (int q = 0; q < 4; q++) s[PA + q] = par[4];
        for (int q = 0; q < 3; q++) s[PC + q] = par[5];
        s[SCORE] = (flags & FLAG_SCORE) ? score[d] : 1.0;
        v[ID] = ctl[CTL_NEXT_ID]++;
        if (flags & FLAG_CLS) v[CLS] = cls[d];
        if (flags & FLAG_T) { for (int k = 0; k < 3; k++) s[T + k] = tt[(size_t)d * 3 + k]; v[HAS_T] = 1; }
        n++;
    }
    int64_t frame = ctl[CTL_FRAME], min_hits = ctl[CTL_MIN_HITS], max_age = ctl[CTL_MAX_AGE];
    int no = 0;
    for (int i = n - 1; i >= 0; i--) {
        double *s = st + (size_t)i * NC;
        int64_t *v = iv + (size_t)i * NI;
        if (v[SINCE] < 1 && (v[STREAK] >= min_hits || frame <= min_hits)) {
            double *o = out + (size_t)no * OUT_COLS;
            state_box(s + POS, o);
            o[4] = (double)v[ID]; o[5] = s[SCORE]; o[6] = (double)v[CLS];
            for (int k = 0; k < 3; k++) o[7 + k] = v[HAS_T] ? s[T + k] : NAN;
            no++;
        }
    }
    int keep = 0;
    for (int i = 0; i < n; i++) {
        if (iv[(size_t)i * NI + SINCE] > max_age) continue;
        copy_track(st, iv, keep, i);
        keep++;
    }
    ctl[CTL_N] = keep;
    ctl[CTL_N_OUT] = no;
    return 0;
}
