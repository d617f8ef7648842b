#!/usr/bin/env python3
# Formats OUT/grid.csv of scenes/twin/interval_grid.sh as the README table:
#   python3 scenes/twin/interval_table.py OUT/grid.csv
# (timing-aware rows; intervals, recursive, WLS and held-out two-point; true-rate rows
# of the intervals and WLS; cells: RMS (mean) of the true K error in ppm.)
import csv,sys,collections
rows=list(csv.DictReader(open(sys.argv[1])))
rows=[r for r in rows if r['update']=='timing_aware' and not (r['method']=='recursive' and r['source']=='true_rates')]
# config name from path is not in CSV: derive from columns
def cfg(r):
    lv=r['levels_deg']; wide = lv.startswith('0.100')
    return (r['config'],r['plant'], r['sensor'], f"{float(r['clock_hz'])/1e6:g} MHz", 'levels 0.1/0.9°' if wide else ('levels 0.2/0.65°' if lv.startswith('0.200') else f'levels {lv}°'), 'dist+hyst '+ ('on' if r['disturbance']=='on' else 'off'))
T=['0.1','0.3','1','3']
tab=collections.OrderedDict()
for r in rows:
    if r['requested_s']=='':
        if r['method'] not in ('wls','two_point_heldout','two_point'): continue
        t='%g'%round(float(r['record_s']),1)
    else:
        if r['method'] in ('wls','two_point_heldout','two_point'): continue
        t=r['requested_s']; t=t.rstrip('0').rstrip('.') if '.' in t else t
    t={'0.1':'0.1','0.3':'0.3','1':'1','3':'3'}.get(t,t)
    key=cfg(r)+(r['case'],r['method'],r['source'])
    tab.setdefault(key,{})[t]=(float(r['gain_error_ppm']),float(r['gain_mean_error_ppm']),r['gain_stated_std_ppm'],int(r['seeds']))
mo={'intervals':0,'recursive':1,'wls':2,'two_point_heldout':3,'two_point':4}
keys=sorted(tab, key=lambda k:(k[1]!='modal',k[0],k[6],k[8]!='estimate',mo.get(k[7],9)))
print("| config | plant | thresholds | clock | levels | disturbances + hysteresis | case | method | source | 0.1 s | 0.3 s | 1 s | 3 s | seeds |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
for k in keys:
    if k[7] in ('two_point',) : continue
    if k[8]=='true_rates' and k[7] not in ('intervals','wls'): continue
    v=tab[k]
    cells=[]
    for t in T:
        if t in v:
            e,m,sd,n=v[t]
            cells.append(f"{e:.0f} ({m:+.0f})")
        else: cells.append('–')
    n=max(x[3] for x in v.values())
    print("| "+" | ".join(k[:6])+f" | {k[6]} | {k[7]} | {k[8]} | "+" | ".join(cells)+f" | {n} |")
