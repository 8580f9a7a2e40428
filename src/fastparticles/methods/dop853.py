"""Dormand-Prince 8(5,3), ``dop853``: the eighth-order pair of Hairer's DOP853
(Hairer, Norsett & Wanner, *Solving ODEs I*, II.10; the code ``dop853.f``),
with its 5th- and 3rd-order error estimators, as scipy's ``DOP853``.

The tableau is the published one (the constants of ``dop853.f``), written
here: 12 stages, and a 13th, the derivative at the step's end (first same as
last).  The driver is :class:`~fastparticles.methods.adaptive.AdaptiveRK`,
the one rk45 uses: only the tableau, the error norm and the controller's
exponent (``-1/8``: the estimate is of order 7) differ.  Dense output is not
used: steps are cut to land on each target time.
"""

import numpy as np

from ..kernels import adaptive_loop as kadapt
from ..kernels import rk as krk
from .adaptive import AdaptiveRK
from .registry import register

__all__ = ["DOP853"]

#: Nodes c_1 .. c_12, then c = 1 for the derivative at the step's end.
C = (0.0,
     0.526001519587677318785587544488e-01,
     0.789002279381515978178381316732e-01,
     0.118350341907227396726757197510,
     0.281649658092772603273242802490,
     0.333333333333333333333333333333,
     0.25,
     0.307692307692307692307692307692,
     0.651282051282051282051282051282,
     0.6,
     0.857142857142857142857142857142,
     1.0,
     1.0)

#: The non-zero entries of A, row by row (row i: {j: a_ij}); row 12 is
#: the eighth-order weights b (the step's end).
A_ROWS: tuple[dict[int, float], ...] = (
    {},
    # row 1
    {0: 5.26001519587677318785587544488e-2},
    # row 2
    {0: 1.97250569845378994544595329183e-2, 1: 5.91751709536136983633785987549e-2},
    # row 3
    {0: 2.95875854768068491816892993775e-2, 2: 8.87627564304205475450678981324e-2},
    # row 4
    {0: 2.41365134159266685502369798665e-1, 2: -8.84549479328286085344864962717e-1,
     3: 9.24834003261792003115737966543e-1},
    # row 5
    {0: 3.7037037037037037037037037037e-2, 3: 1.70828608729473871279604482173e-1,
     4: 1.25467687566822425016691814123e-1},
    # row 6
    {0: 3.7109375e-2, 3: 1.70252211019544039314978060272e-1,
     4: 6.02165389804559606850219397283e-2, 5: -1.7578125e-2},
    # row 7
    {0: 3.70920001185047927108779319836e-2, 3: 1.70383925712239993810214054705e-1,
     4: 1.07262030446373284651809199168e-1, 5: -1.53194377486244017527936158236e-2,
     6: 8.27378916381402288758473766002e-3},
    # row 8
    {0: 6.24110958716075717114429577812e-1, 3: -3.36089262944694129406857109825,
     4: -8.68219346841726006818189891453e-1, 5: 2.75920996994467083049415600797e1,
     6: 2.01540675504778934086186788979e1, 7: -4.34898841810699588477366255144e1},
    # row 9
    {0: 4.77662536438264365890433908527e-1, 3: -2.48811461997166764192642586468,
     4: -5.90290826836842996371446475743e-1, 5: 2.12300514481811942347288949897e1,
     6: 1.52792336328824235832596922938e1, 7: -3.32882109689848629194453265587e1,
     8: -2.03312017085086261358222928593e-2},
    # row 10
    {0: -9.3714243008598732571704021658e-1, 3: 5.18637242884406370830023853209,
     4: 1.09143734899672957818500254654, 5: -8.14978701074692612513997267357,
     6: -1.85200656599969598641566180701e1, 7: 2.27394870993505042818970056734e1,
     8: 2.49360555267965238987089396762, 9: -3.0467644718982195003823669022},
    # row 11
    {0: 2.27331014751653820792359768449, 3: -1.05344954667372501984066689879e1,
     4: -2.00087205822486249909675718444, 5: -1.79589318631187989172765950534e1,
     6: 2.79488845294199600508499808837e1, 7: -2.85899827713502369474065508674,
     8: -8.87285693353062954433549289258, 9: 1.23605671757943030647266201528e1,
     10: 6.43392746015763530355970484046e-1},
    # row 12
    {0: 5.42937341165687622380535766363e-2, 5: 4.45031289275240888144113950566,
     6: 1.89151789931450038304281599044, 7: -5.8012039600105847814672114227,
     8: 3.1116436695781989440891606237e-1, 9: -1.52160949662516078556178806805e-1,
     10: 2.01365400804030348374776537501e-1, 11: 4.47106157277725905176885569043e-2},
)

#: The third-order weights (Hairer's bhh1, bhh2, bhh3), at stages 0, 8, 11.
BHH = {0: 0.244094488188976377952755905512, 8: 0.733846688281611857341361741547,
       11: 0.220588235294117647058823529412e-1}

#: The fifth-order error weights (Hairer's er1, er6 .. er12): E5 below.
ER = {0: 0.1312004499419488073250102996e-1,
      5: -0.1225156446376204440720569753e+1,
      6: -0.4957589496572501915214079952,
      7: 0.1664377182454986536961530415e+1,
      8: -0.3503288487499736816886487290,
      9: 0.3341791187130174790297318841,
      10: 0.8192320648511571246570742613e-1,
      11: -0.2235530786388629525884427845e-1}


def _full(row, n):
    return tuple(float(row.get(j, 0.0)) for j in range(n))


@register
class DOP853(AdaptiveRK):
    """Adaptive Dormand-Prince 8(5,3) (Hairer's DOP853, scipy's ``DOP853``).

    Order 8; 12 derivative evaluations per attempted step (11 stages and the
    derivative at the step's end, which is the next step's first).  Error
    norm (``kernels.rk.error_norm_53``): with ``sc = atol + rtol max(|y0|,
    |y1|)``, ``e5 = sum E5_i k_i / sc`` and ``e3 = sum (b - bhh)_i k_i / sc``
    (per component), ``err = h |e5|^2 / sqrt((|e5|^2 + 0.01 |e3|^2) L)``; the
    controller's exponent is ``-1/8``, the rest (accept when ``err <= 1``,
    factors 0.2 .. 10, safety 0.9, the starting step, landing on target
    times, contact events at planes, the blow-up guard) is
    :class:`~fastparticles.methods.adaptive.AdaptiveRK`'s, shared with rk45.
    """

    name = "dop853"
    order = 8
    error_order = 7
    c = C
    A = tuple(_full(row, i) for i, row in enumerate(A_ROWS))
    b = A[12] + (0.0,)
    #: The weights of the 5th- and 3rd-order error estimates (13 stages).
    E5 = _full(ER, 13)
    E3 = tuple(bj - float(BHH.get(j, 0.0)) for j, bj in enumerate(A[12])) + (0.0,)

    def __init__(self):
        super().__init__()
        self._E5 = np.array(self.E5, np.float64)
        self._E3 = np.array(self.E3, np.float64)

    def est_shape(self, m):
        return (2, m)

    def estimator(self):
        return (kadapt.NORM_53, self._E5, self._E3)

    def error_norm(self, y0, y1, k, h, rtol, atol, est):
        """DOP853's norm of its 5th- and 3rd-order estimates (``kernels.rk.error_norm_53``)."""
        return krk.error_norm_53(y0, y1, k, self._E5, self._E3, h, rtol, atol, est[0], est[1])
