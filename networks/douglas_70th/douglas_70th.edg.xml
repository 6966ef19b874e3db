<?xml version="1.0" encoding="UTF-8"?>
<!-- One through lane per approach and exit, 56 km/h (15.65 m/s). Approaches are 750 m long so that
     evening queues under pre-timed control (50+ vehicles) never block insertion; exits are 250 m. -->
<edges>
    <edge id="N2C" from="N" to="C" numLanes="1" speed="15.65"/>
    <edge id="S2C" from="S" to="C" numLanes="1" speed="15.65"/>
    <edge id="W2C" from="W" to="C" numLanes="1" speed="15.65"/>
    <edge id="E2C" from="E" to="C" numLanes="1" speed="15.65"/>
    <edge id="C2N" from="C" to="N_out" numLanes="1" speed="15.65"/>
    <edge id="C2S" from="C" to="S_out" numLanes="1" speed="15.65"/>
    <edge id="C2W" from="C" to="W_out" numLanes="1" speed="15.65"/>
    <edge id="C2E" from="C" to="E_out" numLanes="1" speed="15.65"/>
</edges>
