"""Fit the mock's mean response (drag_lin, att_kappa2, motor_tau_s) to PX4 SIH's mean velocity in
the vel_step and vel_step_ff flights (both tunings pooled), flown with exact states (estimator
ideal), Nelder-Mead in log space from the current QuadParams defaults.

    PYTHONPATH=$PWD python benchmarks/fit_mock_response.py    # ~3 min on one core
"""
import dataclasses
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import mock_fidelity as mf
from sitl_mock.physics.fidelity import fly_segments, segments_of
from sitl_mock.physics import QuadParams
from scipy.optimize import minimize
refs={}
for man in ('vel_step','vel_step_ff'):
    runs=mf._runs_px4('tuned',man,None)+mf._runs_px4('px4-default',man,None)
    segs=segments_of([r.a for r in runs])
    T=min(r.t[-1] for r in runs); tg=np.arange(0,T,0.1)
    V=np.array([[np.interp(tg,r.t,r.a['est_vel'][:,k].astype(float)) for k in range(2)] for r in runs]).mean(0)
    refs[man]=(segs,tg,V)
fields=('drag_lin','att_kappa2','motor_tau_s')
base=QuadParams()
x0=np.array([getattr(base,f) for f in fields])
def cost(z, verbose=False):
    P=dataclasses.replace(base, **dict(zip(fields, map(float, x0*np.exp(z)))))
    c=[]
    for man,(segs,tg,V) in refs.items():
        f=fly_segments(segs,1,'ideal',params=P)[0]
        M=np.array([np.interp(tg,f.t,f.est_vel[:,k]) for k in range(2)])
        c.append(np.sqrt(np.mean((M-V)**2)))
    if verbose: print(np.round(x0*np.exp(z),3), np.round(c,4), flush=True)
    return sum(x*x for x in c)
print('start', cost(np.zeros(3), True))
res=minimize(cost,np.zeros(3),method='Nelder-Mead',options=dict(maxfev=45, initial_simplex=np.vstack([np.zeros(3),0.25*np.eye(3)])))
print('best'); cost(res.x, True)
