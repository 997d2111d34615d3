"""Close the loop (`quad adapt`): measured flights → extended model → a policy trained on it.

The discrepancy analysis (`discrepancy.analysis`) names what the nominal model gets wrong
and writes the extended vehicle; training (`training.run`) learns a policy on that vehicle
with each fitted parameter randomised within its uncertainty (`adapt.spreads`); the old
and the new policy are then evaluated side by side in the extended model by SPEC §7's
protocol (`training.evaluate`). Its own package because it stands on both discrepancy and
training, which know nothing of each other. Entry point: `adapt.loop.adapt`.
"""
