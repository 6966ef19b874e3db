<?xml version="1.0" encoding="UTF-8"?>
<!-- One through lane per direction, 15.65 m/s; edge "AtoB" runs from A to B (B_out for exits). -->
<edges>
    <edge id="WtoJ1" from="W" to="J1" numLanes="1" speed="15.65"/>
    <edge id="J1toW" from="J1" to="W_out" numLanes="1" speed="15.65"/>
    <edge id="J1toJ2" from="J1" to="J2" numLanes="1" speed="15.65"/>
    <edge id="J2toJ1" from="J2" to="J1" numLanes="1" speed="15.65"/>
    <edge id="J2toJ3" from="J2" to="J3" numLanes="1" speed="15.65"/>
    <edge id="J3toJ2" from="J3" to="J2" numLanes="1" speed="15.65"/>
    <edge id="EtoJ3" from="E" to="J3" numLanes="1" speed="15.65"/>
    <edge id="J3toE" from="J3" to="E_out" numLanes="1" speed="15.65"/>
    <edge id="N1toJ1" from="N1" to="J1" numLanes="1" speed="15.65"/>
    <edge id="J1toN1" from="J1" to="N1_out" numLanes="1" speed="15.65"/>
    <edge id="S1toJ1" from="S1" to="J1" numLanes="1" speed="15.65"/>
    <edge id="J1toS1" from="J1" to="S1_out" numLanes="1" speed="15.65"/>
    <edge id="N2toJ2" from="N2" to="J2" numLanes="1" speed="15.65"/>
    <edge id="J2toN2" from="J2" to="N2_out" numLanes="1" speed="15.65"/>
    <edge id="S2toJ2" from="S2" to="J2" numLanes="1" speed="15.65"/>
    <edge id="J2toS2" from="J2" to="S2_out" numLanes="1" speed="15.65"/>
    <edge id="N3toJ3" from="N3" to="J3" numLanes="1" speed="15.65"/>
    <edge id="J3toN3" from="J3" to="N3_out" numLanes="1" speed="15.65"/>
    <edge id="S3toJ3" from="S3" to="J3" numLanes="1" speed="15.65"/>
    <edge id="J3toS3" from="J3" to="S3_out" numLanes="1" speed="15.65"/>
</edges>
